"""The dynamics study's tables as Markdown (``reports/dynamics/README.md``): the engine × transition
matrix (value, difference from the reference, order for compliant walls, or the reason), one
table per engine (each cell run: setting, contact time, value, precision, status, wall time)."""
from __future__ import annotations

import math

from ..continuation.orbits import NOISE_STEP, OrbitSettings

__all__ = ["dynamics_markdown", "ladder_text"]


def _sci(v: float) -> str:
    """1e-08 as 1e-8."""
    return f"{v:.0e}".replace("e-0", "e-").replace("e+0", "e+")


def _order(o: dict | None) -> str:
    if not o or o.get("order") is None or not math.isfinite(o["order"]):
        return ""
    band = o.get("band")
    band = (f" ± {band:.1g}" if band is not None and math.isfinite(band)
            else f" ({o.get('points', 2)} points: no band)")
    return f"; order {o['order']:.3f}{band}"


def _cell(c: dict) -> str:
    if c["value"] is None:
        return f"— ({c['reason']})"
    d = "" if c["difference"] is None else f" ({c['difference']:+.1e})"
    return f"{c['value']:.9f}{d}{_order(c.get('order'))}"


def _paragraph(intro: str, items) -> list[str]:
    items = list(items)
    return [intro + ", ".join(items) + ".", ""] if items else []


def dynamics_markdown(d: dict, command: str = "") -> str:
    """The matrix and the per-engine tables of ``DynamicsResult.to_dict()``."""
    engines = d["engines"]
    keys = [c["transition"] for c in next(iter(engines.values()))["transitions"]]
    lines = ["# Section 5's transitions on every engine (`mbxval dynamics`)", ""]
    if command:
        lines += [f"Made by `{command}` in {d['wall_time']:.0f} s"
                  + (" (`--quick`)" if d["quick"] else "") + ".", ""]
    lines += ["Value of each transition in q1 (difference from the reference's value in this "
              "run; a compliant wall: at its stiffest setting, and the fitted order of "
              "|value - rigid| against the contact time with its band, the 95 % interval "
              "plus the local orders' bend), or why there is none.  Each value is located to "
              "the precision in the per-engine tables (≤ the study's locate_tol; the bracket of "
              "an Illinois or bisection search along the branch): two engines agree when their "
              "difference is within the sum of their precisions.", "",
              "| engine | method | " + " | ".join(keys) + " |",
              "|---|---|" + "---|" * len(keys)]
    for e, row in engines.items():
        s = row["settings"]
        how = s["method"] + (f" ({ladder_text(s)})" if s["compliant"] else "")
        lines.append(f"| {e} | {how} | " + " | ".join(_cell(c) for c in row["transitions"])
                     + " |")
    lines += [""]
    bias = d.get("sweep_bias") or {}
    lines += _paragraph(
        "A sweep engine's difference is taken from the reference's value found by the same "
        "sweep (same classifier, grid and bisection): the sweep sees an attractor's end, late or "
        "early by the slow convergence near the transition.  On the reference, sweep minus "
        "continuation: ", (f"{t} {v:+.1e}" for t, v in bias.items()))
    pert = d.get("reference_perturbation") or {}
    lines += _paragraph(
        "The reference through its perturbation tangent (central differences, the tangent every "
        "restart engine's continuation uses), minus its variational value, and the forcing "
        "periods that location integrated (a perturbation engine's cell projects its time as the "
        "periods left of these at its own measured seconds per period): ",
        (f"{t} " + (f"{r['difference']:+.1e}" if r.get("difference") is not None
                    else r["status"]) + f" ({r['periods']:.0f} periods)" for t, r in pert.items()))
    base = OrbitSettings()
    lines += [
        "A perturbation tangent's cell first measures its period map's noise δ at the start (the "
        "map noise column: the largest second difference over the six axes at step "
        f"{_sci(NOISE_STEP)}, what an error-controlled integrator's changing steps leave) and "
        "shoots to 2δ and differences at ε = (3δ / |∂³P|)^(1/3) where these exceed the defaults "
        f"{_sci(base.newton_tol)} and {_sci(base.tangent_eps)} (``noise_settings``).", ""]
    for why in d["left_out"]:
        lines.append(f"* left out: {why}")
    lines += ["", "## Per engine", ""]
    recs = d["records"]
    for e, row in engines.items():
        s = row["settings"]
        lines += [f"### {e}", "", f"{s['method']}"
                  + (f" ({s['why_sweep']})" if s.get("why_sweep") else "")
                  + f"; tangent {s['tangent']}; impacts {s['impacts']}; "
                  + "".join(f"{k} {v}; " for k, v in (s.get("options") or {}).items())
                  + f"{row['wall_time']:.0f} s in all.", "",
                  "| transition | kind | setting | value | precision | |μ| (largest 3) | status "
                  "| map noise | periods | estimated s | s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in recs if r["engine"] == e):
            mu = ", ".join(f"{math.hypot(*m):.6f}" for m in (r.get("multipliers") or [])[:3])
            setting = "" if r.get("setting_value") is None else _rung(s, r["setting_value"])
            if r.get("method", s["method"]) != s["method"]:
                setting = f"by {r['method']}" + (f", {setting}" if setting else "")
            val = "—" if r["value"] is None else f"{r['value']:.10f}"
            prec = "" if r.get("precision") is None else f"{r['precision']:.1g}"
            status = r["status"] + ("" if r["status"] == "ok" else f": {r['message']}")
            work = r.get("periods")
            work = "" if work is None or not math.isfinite(work) or not work else f"{work:.0f}"
            est = "" if r.get("estimate") is None else f"{r['estimate']:.0f}"
            noise = "" if r.get("noise") is None else f"{r['noise']:.1e}"
            lines.append(f"| {r['transition']} | {r['kind']} | {setting} | {val} | {prec} | {mu} "
                         f"| {status} | {noise} | {work} | {est} | {r['wall_time']:.0f} |")
        lines.append("")
    return "\n".join(lines)


def _rung_options(s: dict, value) -> dict:
    """A compliant wall's options at ``value`` of its setting (the plan's ``rungs``; a plan
    written before rungs existed: the setting alone)."""
    rungs = s.get("rungs") or [{s["setting"]: v} for v in s["values"]]
    return rungs[s["values"].index(value)] if value in s["values"] else {s["setting"]: value}


def _rung(s: dict, value) -> str:
    """'stiffness 1e+06' or, where the engine refines another option with it,
    'stiffness 1e+06, time_step 0.0001'."""
    return ", ".join(f"{k} {v:g}" for k, v in _rung_options(s, value).items())


def ladder_text(s: dict) -> str:
    """A compliant wall's ladder, an option at a time: 'stiffness 1e+06, 1e+07, 1e+08' (and
    '; time_step ...' for an option refined with it)."""
    rungs = [_rung_options(s, v) for v in s["values"]]
    names = list(dict.fromkeys(k for r in rungs for k in r))
    return "; ".join(f"{k} " + ", ".join(f"{r[k]:g}" for r in rungs if k in r) for k in names)
