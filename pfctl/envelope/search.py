"""One-dimensional level searches of the envelope (docs/theory.md sec. 6.10.2, 6.10.11):
the largest ``c`` with ``bound(c) < limit`` for an increasing, costly ``bound`` (a grid
bound over ``{V1 <= c}``), from bisection to log-log Newton steps. Pure functions of
their callables; no I/O.
"""

from __future__ import annotations

import numpy as np


def bisect(ok, hi, rtol=1e-3, lo=0.0):
    """Largest ``c`` in ``[lo, hi]`` with ``ok(c)`` (``ok`` monotone), to ``rtol``."""
    if ok(hi):
        return hi
    if lo <= 0:
        lo = 0.5 * hi
        while not ok(lo):
            hi, lo = lo, 0.5 * lo
            if lo < 1e-12:
                return 0.0
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def coarse_level(bound, hi, limit, rtol=1e-2, slope=0.5, steps=12):
    """Largest ``c`` in ``(0, hi]`` with ``bound(c) < limit`` (``bound`` increasing) to
    ``rtol``, as the bisection of :func:`bisect` from ``hi`` decides it, in fewer
    evaluations: Newton steps on ``log bound`` against ``log c`` down from ``hi`` (first
    ``slope``, then the secant of the last two evaluations; a step at most a factor 64)
    until a level passes, then :func:`largest_below` on the bracket (a certified bound
    within 0.1 % of ``limit`` ends it early). Falls back to :func:`bisect` below the last
    failing level if no level passes within ``steps``; 0.0 if nothing down to 1e-12 does."""
    la = np.log(limit)
    x, hx = np.log(hi), float(np.log(bound(hi)))
    if hx < la:
        return float(hi)
    prev = None
    for _ in range(steps):
        if prev is not None and abs(x - prev[0]) > 1e-12:
            sec = (hx - prev[1]) / (x - prev[0])
            slope = sec if np.isfinite(sec) and sec > 0.02 else slope
        step = float(np.clip((la - 1e-3 - hx) / slope, -np.log(64.0), -1e-3))
        prev, x = (x, hx), x + step
        if x < np.log(1e-12):
            return 0.0
        hx = float(np.log(bound(float(np.exp(x)))))
        if hx < la:
            return largest_below(bound, float(np.exp(x)), float(np.exp(prev[0])), limit,
                                  rtol=rtol, btol=1e-3)
    return bisect(lambda cc: bound(cc) < limit, float(np.exp(x)), rtol=rtol)


def largest_below(bound, lo, hi, limit, rtol=5e-3, btol=1e-3):
    """Largest ``c`` in ``[lo, hi]`` with ``bound(c) < limit``, ``bound`` increasing.

    ``lo`` is known to be certified. Regula falsi (Illinois) on ``log bound`` against
    ``log c`` (the bound grows about like a power of ``c``): a few grid evaluations
    instead of the eight of a bisection to 0.5 %. Stops when the bracket is within
    ``rtol`` or the certified end's bound is within ``btol`` of ``limit``.
    """
    def h(c):
        return float(np.log(bound(c) / limit))

    a, b = np.log(lo), np.log(hi)
    ha, hb = h(lo), h(hi)
    if hb < 0:
        return hi
    if not ha < 0:  # the fine grid is more pessimistic than the coarse one here
        return bisect(lambda cc: bound(cc) < limit, lo, rtol=rtol)
    wa, wb, side = ha, hb, 0          # Illinois: halve the weight of a stuck end
    while b - a > rtol and ha < -btol:
        x = b - wb * (b - a) / (wb - wa)
        x = min(max(x, a + 0.05 * (b - a)), b - 0.05 * (b - a))  # keep inside the bracket
        hx = h(np.exp(x))
        if hx < 0:
            a, ha, wa = x, hx, hx
            wb = wb / 2 if side == -1 else wb
            side = -1
        else:
            b, hb, wb = x, hx, hx
            wa = wa / 2 if side == 1 else wa
            side = 1
    return float(np.exp(a))


def coarse_slope(memo: dict, nn: int, limit: float) -> float:
    """``d log bound / d log c`` of the coarse grid's evaluations (``memo``: ``(c, n) ->``
    per-curvature bounds) across its crossing of the limit: the secant between the largest
    certified level and the smallest one above it (0.25 if there is no such pair)."""
    pts = sorted((c, max(b.max() for b, _ in v)) for (c, n), v in memo.items() if n == nn)
    below = [p for p in pts if p[1] < limit]
    above = [p for p in pts if p[1] >= limit]
    if not below or not above:
        return 0.25
    (c0, b0), (c1, b1) = below[-1], above[0]
    s = np.log(b1 / b0) / np.log(c1 / c0)
    return float(s) if np.isfinite(s) and s > 0.02 else 0.25


def predicted_level(bound, c0, slope, hi, limit, rtol=5e-3, btol=1e-3, steps=6):
    """Largest ``c`` in ``(0, hi]`` with ``bound(c) < limit`` (``bound`` increasing), as
    :func:`largest_below` decides it (bracket within ``rtol`` or a
    certified bound within ``btol`` of ``limit``), from a first guess ``c0``: Newton steps on
    ``log bound`` against ``log c`` with the coarse grid's slope (then the secant of the
    fine evaluations), aimed at ``btol / 2`` below the limit, until a certified end is
    within ``btol`` (usually one step) or the limit is bracketed (then Illinois on the
    bracket). Every returned level is one ``bound`` certified (``hi`` itself if it is)."""
    la, lh, tgt = np.log(limit), np.log(hi), np.log(limit) - 0.5 * btol
    a = b = prev = None                   # (log c, log bound, c): certified, not
    x = min(np.log(c0), lh)
    for _ in range(steps):
        cx = float(hi) if x >= lh else float(np.exp(x))  # hi itself, not exp(log(hi))
        hx = float(np.log(bound(cx)))
        if hx < la:
            a = (x, hx, cx) if a is None or x > a[0] else a
            if hx >= la - btol or x >= lh:
                return cx
        else:
            b = (x, hx, cx) if b is None or x < b[0] else b
        if a is not None and b is not None:
            return largest_below(bound, a[2], b[2], limit, rtol, btol)
        if prev is not None and abs(x - prev[0]) > 1e-9:  # then the secant of the grid
            sec = (hx - prev[1]) / (x - prev[0])
            slope = sec if np.isfinite(sec) and sec > 0 else slope
        prev = (x, hx)
        x = min(x + float(np.clip((tgt - hx) / slope, -np.log(2), np.log(2))), lh)
    if a is not None:
        return a[2]
    return bisect(lambda cc: bound(cc) < limit, b[2], rtol=rtol)


def coarse_slopes(memo: dict, nn: int, limit: float) -> np.ndarray:
    """Per thruster, ``d log bound_i / d log c`` of the coarse grid's evaluations
    (``memo``: ``(c, n) ->`` per-curvature ``(bound, share)``) across the crossing of the
    limit: the secant between the largest certified level and the smallest one above it
    (0.25 where it is not positive, or without such a pair)."""
    pts = sorted((c, np.max([b for b, _ in v], axis=0)) for (c, n), v in memo.items()
                 if n == nn)
    below = [p for p in pts if p[1].max() < limit]
    above = [p for p in pts if p[1].max() >= limit]
    if not below or not above:
        return np.full(len(pts[0][1]) if pts else 1, 0.25)
    (c0, b0), (c1, b1) = below[-1], above[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(b1 / b0) / np.log(c1 / c0)
    return np.where(np.isfinite(s) & (s > 0.02), s, 0.25)


def predicted_level_rows(rows, c0, slopes, hi, limit, rtol=5e-3, btol=1e-3, steps=6):
    """:func:`predicted_level` with one Newton step per thruster: ``rows(c)`` gives each
    thruster's bound, each is about a power of ``c`` (``slopes``, then the secant of the
    last two fine evaluations, per thruster), and the next level is where the first of
    them reaches the target ``btol / 2`` below ``limit``. The maximum over thrusters has a
    kink where the binding thruster changes (paper_circle: thruster 1 below 75 m^2,
    thruster 4 above), which a Newton step on the maximum does not see. Stops as
    :func:`largest_below` decides (a certified bound within ``btol`` of ``limit``, or a
    bracket within ``rtol``); a step that leaves the bracket hands it to
    :func:`largest_below`. Every returned level is one ``rows`` certified (``hi`` itself if
    it is)."""
    def bound(cc):
        return float(np.max(rows(cc)))

    la, lh, tgt = np.log(limit), np.log(hi), np.log(limit) - 0.5 * btol
    slopes = np.asarray(slopes, float)
    a = b = prev = None                   # (log c, c): certified, not
    x = min(np.log(c0), lh)
    for _ in range(steps):
        cx = float(hi) if x >= lh else float(np.exp(x))  # hi itself, not exp(log(hi))
        hv = np.log(np.maximum(np.asarray(rows(cx), float), 1e-300))
        if hv.max() < la:
            a = (x, cx) if a is None or x > a[0] else a
            if hv.max() >= la - btol or x >= lh:
                return cx
        else:
            b = (x, cx) if b is None or x < b[0] else b
        if a is not None and b is not None and b[0] - a[0] <= rtol:
            return a[1]
        if prev is not None and abs(x - prev[0]) > 1e-9:
            with np.errstate(divide="ignore", invalid="ignore"):
                sec = (hv - prev[1]) / (x - prev[0])
            slopes = np.where(np.isfinite(sec) & (sec > 0.02), sec, slopes)
        prev = (x, hv)
        xn = x + float(np.clip(np.min((tgt - hv) / slopes), -np.log(2), np.log(2)))
        if a is not None and b is not None and not a[0] < xn < b[0]:
            return largest_below(bound, a[1], b[1], limit, rtol, btol)
        x = min(xn, lh)
    if a is not None and b is not None:
        return largest_below(bound, a[1], b[1], limit, rtol, btol)
    if a is not None:
        return a[1]
    return bisect(lambda cc: bound(cc) < limit, b[1], rtol=rtol)
