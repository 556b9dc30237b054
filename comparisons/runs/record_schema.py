"""Schemas of JSON records, for what a results store reads back on ``--resume``.

A schema is ``{field: type}``; a field written ``"?name"`` may be absent.  Types are strings:

* ``"str"``, ``"bool"``, ``"int"`` (an integer, not a bool), ``"number"`` (an int or float,
  not a bool, or the strings ``"inf"``/``"-inf"`` that :func:`~.store.jsonable` writes for
  infinities), ``"dict"``, ``"any"``;
* a trailing ``?``: null is allowed too (NaN is written as null);
* ``"[T]"``: a list of T; ``"[T]6"``: of exactly 6; ``"{T}"``: a table of T values.

:func:`check` returns None for a record that matches, else one line naming the field and what
was wrong (``field periods_run: expected an integer, got '40'``).  Keys a schema does not name
are allowed (newer records may carry more; the studies read only the named ones).
"""
from __future__ import annotations

__all__ = ["check", "check_value"]


def _show(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


_NAMES = {"str": "a string", "bool": "true or false", "int": "an integer", "number": "a number",
          "dict": "a table"}


def check_value(value, kind: str, where: str) -> str | None:
    """None if ``value`` is of ``kind`` (see the module docstring), else what is wrong."""
    if kind.endswith("?"):
        if value is None:
            return None
        kind = kind[:-1]
    if kind.startswith("["):
        close = kind.rindex("]")
        inner, size = kind[1:close], kind[close + 1:]
        if not isinstance(value, list):
            return f"{where}: expected a list, got {_show(value)}"
        if size and len(value) != int(size):
            return f"{where}: expected {size} values, got {len(value)}"
        for i, item in enumerate(value):
            problem = check_value(item, inner, f"{where}[{i}]")
            if problem:
                return problem
        return None
    if kind.startswith("{"):
        if not isinstance(value, dict):
            return f"{where}: expected a table, got {_show(value)}"
        for k, item in value.items():
            problem = check_value(item, kind[1:-1], f"{where}.{k}")
            if problem:
                return problem
        return None
    ok = {"any": True,
          "str": isinstance(value, str),
          "bool": isinstance(value, bool),
          "int": isinstance(value, int) and not isinstance(value, bool),
          "number": (isinstance(value, (int, float)) and not isinstance(value, bool))
          or value in ("inf", "-inf"),
          "dict": isinstance(value, dict)}.get(kind)
    if ok is None:
        raise ValueError(f"schema: unknown type {kind!r}")
    if ok:
        return None
    return f"{where}: expected {_NAMES.get(kind, kind)}, got {_show(value)}"


def check(record, schema: dict) -> str | None:
    """None if ``record`` (a dict) matches ``schema``, else one line naming the field."""
    if not isinstance(record, dict):
        return f"expected a table, got {_show(record)}"
    for name, kind in schema.items():
        optional = name.startswith("?")
        field = name.lstrip("?")
        if field not in record:
            if optional:
                continue
            return f"field {field}: missing"
        problem = check_value(record[field], kind, f"field {field}")
        if problem:
            return problem
    return None
