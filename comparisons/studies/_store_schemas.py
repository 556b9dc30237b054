"""What each study's results store holds: the schema of its records, checked on ``--resume``.

One validator per study (:data:`VALIDATORS`, by the store's study name), written against the
JSON forms of :mod:`._records` (``BasinCell.to_dict``, ``BifurcationPoint.to_dict``) and of the
work-precision study's run records (:func:`~mbxval.comparisons.studies.workprecision.errors.run_task`); each returns
None for a usable record, else one line naming the field (a record missing a field, a number
given as a string), which the store reports with its file and line.
"""
from __future__ import annotations

from ..runs.record_schema import check

__all__ = ["VALIDATORS", "validator"]

STATE = "[number]6"

_BASIN = {
    "infeasible": {"feasible": "bool", "kind": "str", "status": "str"},
    "failed": {"feasible": "bool", "kind": "str", "status": "str", "message": "str",
               "periods_run": "int"},
    "ok": {"feasible": "bool", "kind": "str", "status": "str", "period": "int?", "how": "str",
           "residual": "number?", "impacts_per_period": "number", "cycle": f"[{STATE}]?",
           "periods_run": "int", "x_final": f"{STATE}?", "wall_time": "number",
           "?points": f"[{STATE}]?"},
}

_POINT = {"value": "number", "branch": "str", "index": "int", "status": "str", "message": "str",
          "section": f"[{STATE}]", "impacts_per_period": "number?", "exponents": "[number?]?",
          "kind": "str", "period": "int?", "?how": "str", "?residual": "number?", "carry": "[number]",
          "wall_time": "number", "?exponents_error": "str", "?recognised": "bool"}

_WORKPRECISION = {"status": "str", "message": "str", "errors": "{number?}", "details": "dict",
                  "?cpu": "number", "?wall": "number", "?build_cpu": "number", "?repeats": "int",
                  "?time_units": "number", "?t_final": "number", "?cpu_per_time_unit": "number",
                  "?exponents": "[number?]", "?stderr": "[number?]", "?method": "str"}


_MAP_POINT = {"i1": "int", "i2": "int", "v1": "number", "v2": "number", "status": "str",
              "kind": "str", "period": "int?", "impacts_per_period": "number",
              "lambda1": "number?", "periods_run": "int", "how": "str", "message": "str"}
_MAP_BLOCK = {"points": "[dict]", "carry": "dict"}


def basin_cell(record: dict) -> str | None:
    status = record.get("status") if isinstance(record, dict) else None
    if status not in _BASIN:
        return f"field status: expected one of {', '.join(_BASIN)}, got {status!r}"
    return check(record, _BASIN[status])


def bifurcation_point(record: dict) -> str | None:
    return check(record, _POINT)


def workprecision_run(record: dict) -> str | None:
    return check(record, _WORKPRECISION)


def parameter_map_block(record: dict) -> str | None:
    """A block of a parameter map (:func:`~mbxval.comparisons.studies.sweeps.parameter_map.map_block`)."""
    err = check(record, _MAP_BLOCK)
    if err is None:
        for k, p in enumerate(record["points"]):
            err = check(p, _MAP_POINT)
            if err is not None:
                return f"points[{k}]: {err}"
    return err


#: study name of a store -> its record validator
VALIDATORS = {"basins": basin_cell, "bifurcation": bifurcation_point,
              "bifurcation-refine": bifurcation_point, "workprecision": workprecision_run,
              "parameter-map": parameter_map_block}


def validator(study: str):
    """The record validator of a study's store (None for a study without a schema)."""
    return VALIDATORS.get(study)
