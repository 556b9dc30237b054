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

__all__ = ["to_dataset", "from_dataset", "summarize"]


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


def summarize(d: dict) -> dict:
    """A result's :meth:`to_dict` in brief: the plan and its measured costs, per figure the
    fractions next to the reference's and the agreement, per column the exponents, error bars,
    differences from the reference and the sum rule (rounded)."""
    def r(v, nd=6):
        return None if v is None else round(float(v), nd)
    basins_ = {f: {"resolution": b["resolution"],
                   "fractions": {k: r(v, 4) for k, v in b["fractions"].items()},
                   "reference_fractions": {k: r(v, 4)
                                           for k, v in b["reference_fractions"].items()},
                   "agrees": b["agreement"].get("agrees"),
                   "worst": max([abs(a["difference"]) / a["bound"]
                                  for a in b["agreement"].get("attractors", [])] or [0.0]),
                   "disagreeing_cells": b["agreement"].get("disagreeing_cells"),
                   "cells": b["agreement"].get("cells"),
                   "figure_within": all(x["within"] for x in b.get("figure", [])),
                   "cell_seconds": r(b.get("cell_seconds"), 4)}
               for f, b in d["basins"].items()}
    cols = []
    for c in d["spectra"]:
        row = {"column": c["column"], "status": c["status"]}
        if c["status"] != "ok":
            row["reason"] = c.get("reason")
        else:
            sc = c.get("sum_check") or {}
            row |= {"method": c.get("method"),
                    "exponents": [r(v) for v in c["exponents"]],
                    "error": [r(v, 8) for v in c["error"]],
                    "difference": [r(v, 8) for v in c.get("difference", [])],
                    "max_sigma": r(c.get("max_sigma"), 3),
                    "sum_check": {"exponent_sum": r(sc.get("exponent_sum")),
                                  "contraction_rate": r(sc.get("contraction_rate")),
                                  "tolerance": r(sc.get("tolerance"), 9),
                                  "holds": sc.get("holds")},
                    "seconds": r(c.get("wall_time"), 2)}
        cols.append(row)
    plan_ = dict(d["plan"])
    plan_.pop("reasons")
    return {"engine": d["engine"], "status": d["status"], "plan": plan_,
            "wall_time": round(d["wall_time"], 1), "basins": basins_, "spectra": cols}
