"""Transitions and periodic windows read off the points of a bifurcation diagram (Fig. 4).

A point's *signature* is (kind, period, impacting or not); neighbouring
points of a branch with different signatures, or whose sections are far apart
(a *jump*: the followed attractor vanished), mark a transition between them.
Pure functions of :class:`~mbxval.comparisons.studies._records.BifurcationPoint` records; nothing is run.
"""
from __future__ import annotations

from .._records import BifurcationPoint, Transition, Window
from .classify import ClassifySettings, set_distance

__all__ = ["signature", "label", "section_jump", "find_transitions", "find_windows"]

#: points a new non-periodic kind must persist for to count as a transition
PERSIST = 3


def signature(point: BifurcationPoint) -> tuple:
    """(kind, period, impacting) of a point; impacting is None when the impact rate is unknown."""
    ipp = point.impacts_per_period
    return (point.kind, point.period, bool(ipp) if ipp is not None else None)


def label(sig) -> str:
    """A signature in words, e.g. 'period-2 with impacts', 'chaotic without impacts'."""
    kind, period, impacting = sig
    s = f"period-{period}" if kind == "periodic" else str(kind)
    return s + (" with impacts" if impacting else " without impacts" if impacting is False else "")


def _transition_kind(a, b) -> str:
    ka, kb = a[0], b[0]
    if ka == kb == "periodic" and a[1] != b[1]:
        return "period-doubling" if b[1] == 2 * a[1] else "period-change"
    if ka != kb:
        return f"{ka}-to-{kb}"
    if a[2] != b[2]:
        return "impacts-onset" if b[2] else "impacts-end"
    return "jump"


def _tail(point: BifurcationPoint):
    sec = point.section
    if point.kind == "periodic" and point.period:
        return sec[-point.period:]
    return sec[-40:]


def section_jump(a: BifurcationPoint, b: BifurcationPoint,
                 settings: ClassifySettings | None = None) -> tuple[bool, float | None]:
    """Whether neighbouring points a, b lie on different attractors, and the section distance.

    With a periodic side: the symmetric max-min distance of the cycle(s) and
    the other section exceeds ``jump_tol`` (a torus or a period doubling grows
    continuously out of the cycle, a jump does not).  Both non-periodic: the
    impact rates differ by more than 20 % + 0.05 per period (sparse chaotic
    clouds are not compared point by point); the distance is then None.
    """
    settings = settings or ClassifySettings()
    if a.kind == "periodic" or b.kind == "periodic":
        d = set_distance(_tail(a), _tail(b))
        return d > settings.jump_tol, d
    ra, rb = a.impacts_per_period or 0.0, b.impacts_per_period or 0.0
    return abs(ra - rb) > 0.2 * max(ra, rb) + 0.05, None


def _smoothed_signatures(rs: list[BifurcationPoint]) -> list[tuple]:
    """Signatures along a branch with short flickers between non-periodic kinds removed.

    A run of fewer than :data:`PERSIST` points of one non-periodic kind between
    points of another non-periodic kind (same impacting status) takes the
    preceding kind: quasi-periodic, chaotic and hyperchaotic are told apart by
    finite-time exponents, which wander across the thresholds.
    """
    sigs = [signature(r) for r in rs]
    out = list(sigs)
    i = 1
    while i < len(out):
        prev = out[i - 1]
        if sigs[i] != prev and "periodic" not in (sigs[i][0], prev[0]) and sigs[i][2] == prev[2]:
            j = i
            while j < len(sigs) and sigs[j] == sigs[i]:
                j += 1
            nxt = sigs[j] if j < len(sigs) else None
            if j - i < PERSIST and (nxt is None or nxt[0] != "periodic"):
                out[i:j] = [prev] * (j - i)
            i = j
        else:
            i += 1
    return out


def _ok_by_branch(points, order: str) -> list[tuple[str, list[BifurcationPoint]]]:
    """(branch, its successful points sorted by ``order``) for each branch, by name."""
    by_branch: dict[str, list] = {}
    for r in points:
        if r.ok:
            by_branch.setdefault(r.branch, []).append(r)
    return [(name, sorted(rs, key=lambda r: getattr(r, order)))
            for name, rs in sorted(by_branch.items())]


def find_transitions(points, settings: ClassifySettings | None = None) -> list[Transition]:
    """Transitions along each branch, in the branch's sweep direction (by point index).

    Between consecutive points a -> b of a branch: a change of the signature
    (kind, period, impacting or not) is a transition named by its two sides
    (``periodic-to-quasi-periodic``, ``period-doubling``, ``impacts-onset``,
    ``chaotic-to-periodic``, ...); a section that moves by more than
    ``jump_tol`` is a ``jump`` (:func:`section_jump`), flagged on any
    transition.  ``value`` is the midpoint of ``between`` = (a, b).  A change
    between two non-periodic kinds (told apart by finite-time exponents near
    their thresholds) counts only if the new kind persists for :data:`PERSIST`
    points.  Failed points are skipped.  ``settings``: ``jump_tol`` (None: the defaults).
    """
    settings = settings or ClassifySettings()
    out = []
    for name, rs in _ok_by_branch(points, "index"):
        sigs = _smoothed_signatures(rs)
        for i, (a, b) in enumerate(zip(rs, rs[1:])):
            sa, sb = sigs[i], sigs[i + 1]
            jump, dist = section_jump(a, b, settings)
            if sa == sb and not jump:
                continue
            kind = _transition_kind(sa, sb) if sa != sb else "jump"
            out.append(Transition(kind=kind, value=0.5 * (a.value + b.value), branch=name,
                                  between=(a.value, b.value), from_=label(sa), to=label(sb),
                                  jump=bool(jump), distance=dist))
    return out


def find_windows(points) -> list[Window]:
    """Periodic windows: maximal runs of periodic points with non-periodic points on both sides,
    with the outermost periodic values of each run (sorted by parameter)."""
    out = []
    for name, rs in _ok_by_branch(points, "value"):
        per = [r.kind == "periodic" for r in rs]
        i = 0
        while i < len(rs):
            if per[i]:
                j = i
                while j + 1 < len(rs) and per[j + 1]:
                    j += 1
                if i > 0 and j + 1 < len(rs):
                    periods = sorted({rs[k].period for k in range(i, j + 1)})
                    out.append(Window(branch=name, range=(rs[i].value, rs[j].value),
                                      period=tuple(periods)))
                i = j + 1
            else:
                i += 1
    return out
