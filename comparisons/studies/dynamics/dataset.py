"""An :class:`~.attractors.AttractorsResult` as an :class:`xarray.Dataset` (NetCDF-writable).

Table 1's spectra by (column, exponent) (nats per unit non-dimensional time; exponent 1..7
of the 7-D system, Eq. 24), the basin fractions of Figs. 5a/6a by (figure, attractor) in the
reference's attractor order; NaN where not computed.  The complete result is kept as JSON in
the attribute ``result_json``, so a NetCDF file gives back :meth:`to_dict` exactly
(:func:`from_dataset`).
"""
from __future__ import annotations

import json

import numpy as np

__all__ = ["to_dataset", "from_dataset"]


def _vec(v, n=7):
    out = np.full(n, np.nan)
    if v is not None:
        a = np.asarray([np.nan if x is None else x for x in v], float)[:n]
        out[:a.size] = a
    return out


def to_dataset(d: dict):
    """The Dataset of a result's :meth:`to_dict` (see the module docstring)."""
    import xarray as xr

    cols = [s["column"] for s in d["spectra"]]
    spec = {name: (("column", "exponent"), np.array([_vec(s.get(key)) for s in d["spectra"]]))
            for name, key in (("exponents", "exponents"), ("error", "error"),
                              ("reference", "reference"), ("reference_error", "reference_error"),
                              ("difference", "difference"), ("paper_bits", "paper_bits"))}
    def num(v):
        return np.nan if v is None else float(v)
    sums = {name: ("column", np.array([num((s.get("sum_check") or {}).get(key))
                                       for s in d["spectra"]]))
            for name, key in (("exponent_sum", "exponent_sum"),
                              ("contraction_rate", "contraction_rate"),
                              ("sum_tolerance", "tolerance"))}
    figs = sorted(d["basins"])
    m = max([len(d["basins"][f].get("agreement", {}).get("attractors", [])) for f in figs] or [0])
    frac = np.full((len(figs), m), np.nan)
    reff, bound = frac.copy(), frac.copy()
    labels = np.full((len(figs), m), "", dtype=object)
    for i, f in enumerate(figs):
        for j, row in enumerate(d["basins"][f].get("agreement", {}).get("attractors", [])):
            frac[i, j], reff[i, j] = row["fraction"], row["reference_fraction"]
            bound[i, j], labels[i, j] = row["bound"], row["attractor"]
    ds = xr.Dataset(
        {**spec, **sums,
         "column_status": ("column", np.array([s["status"] for s in d["spectra"]], dtype=object)),
         "basin_fraction": (("figure", "attractor"), frac),
         "reference_fraction": (("figure", "attractor"), reff),
         "fraction_bound": (("figure", "attractor"), bound),
         "attractor_label": (("figure", "attractor"), labels.astype(str))},
        coords={"column": cols, "exponent": np.arange(1, 8), "figure": figs,
                "attractor": np.arange(m)},
        attrs={"engine": d["engine"], "status": d["status"], "quick": int(d["quick"]),
               "unit": "nats per unit non-dimensional time",
               "reasons": json.dumps(d["reasons"], sort_keys=True),
               "result_json": json.dumps(d, sort_keys=True)})
    ds["column_status"] = ds["column_status"].astype(str)
    return ds


def from_dataset(ds) -> dict:
    """The :meth:`to_dict` a Dataset of :func:`to_dataset` was made from."""
    return json.loads(ds.attrs["result_json"])
