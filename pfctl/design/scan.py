"""The period searches of the certificates: the largest ``T`` [s] with a positive margin.

:func:`first_failure` brackets a sign change of ``margin(T)`` on the ladder of periods
``T_k = T_lo 2^k`` and :func:`refine` narrows the bracket to a relative width ``rtol``
(docs/theory.md sec. 10.5). Used by :mod:`pfctl.design.sampled` (the sampled-data
``T_max``), :mod:`pfctl.design.lag` (``T_lag_max``) and :mod:`pfctl.verify`. No I/O.
"""

from __future__ import annotations

import math

import numpy as np

SCAN_FACTOR = 2.0
"""Ratio of successive periods of the ladder of :func:`first_failure`."""


def ladder_top(T_lo: float, T_hi: float) -> int:
    """Index ``K`` of the last ladder period: the largest ``k`` with ``T_lo 2^k <= T_hi``,
    at least 1 (the scan always looks at ``2 T_lo``)."""
    K = 1
    while math.ldexp(T_lo, K + 1) <= T_hi:
        K += 1
    return K


def ladder_index(T: float, T_lo: float, K: int) -> int:
    """The ladder index ``k`` with ``T_lo 2^k <= T < T_lo 2^(k+1)``, clipped to ``[0, K]``
    (``T`` is clipped to ``[T_lo, T_lo 2^K]`` first: ``T / T_lo`` could overflow);
    ``K // 2`` for a ``T`` that is not finite and positive."""
    if not (np.isfinite(T) and T > 0):
        return K // 2
    T = min(max(T, T_lo), math.ldexp(T_lo, K))
    k = int(math.floor(math.log2(T / T_lo)))
    while k > 0 and math.ldexp(T_lo, k) > T:  # rounding of log2 at a ladder period
        k -= 1
    while math.ldexp(T_lo, k + 1) <= T:
        k += 1
    return min(max(k, 0), K)


def first_failure(margin, T_lo: float = 1e-3, T_hi: float = 1e3, rtol: float = 1e-3,
                  start: float | None = None) -> float:
    """A largest ``T`` [s] with ``margin(T) > 0``: the end of a certified interval.

    The periods looked at first are the ladder ``T_k = T_lo 2^k``, ``k = 0 .. K``
    (:func:`ladder_top`; factor :data:`SCAN_FACTOR`). The search finds two neighbours
    ``T_k`` (passes, ``margin > 0``) and ``T_{k+1}`` (fails) by galloping from the ladder
    period at or below ``start`` (up while it passes, down while it fails, doubling the
    step in ladder indices) and then bisecting the indices between the latest pass and
    the earliest failure; without ``start`` it begins in the middle of the ladder. Every
    period it looked at below the returned one passed and every one above failed; the
    ladder periods it did not look at are not checked (where the margin changes sign once
    on the ladder, as on every shipped config, the bracket is the one of a plain scan up
    from ``T_lo``, at ``log2(K)`` evaluations instead of ``k + 2``). The bracket is then
    narrowed by :func:`refine` to relative width ``rtol``; the returned period always
    passed. 0.0 if no ladder period it visits passes (a failing ``T_lo`` alone does not
    give 0.0: the search may find a pass above it); ``T_K`` if ``T_K`` passes. A
    non-finite margin (the centre matrix not Schur) counts as -1.
    """
    def g(T):
        v = float(margin(T))
        return v if np.isfinite(v) else -1.0

    K = ladder_top(T_lo, T_hi)
    seen: dict[int, float] = {}

    def at(k):
        if k not in seen:
            seen[k] = g(math.ldexp(T_lo, k))
        return seen[k]

    lo, hi = -1, K + 1  # virtual: a pass below T_lo and a failure above T_K
    k = ladder_index(start, T_lo, K) if start is not None else K // 2
    step = 1
    if at(k) > 0:
        lo = k
        while lo < K:
            k = min(lo + step, K)
            if at(k) > 0:
                lo, step = k, 2 * step
            else:
                hi = k
                break
    else:
        hi = k
        while hi > 0:
            k = max(hi - step, 0)
            if at(k) > 0:
                lo = k
                break
            hi, step = k, 2 * step
    while hi - lo > 1:
        k = (lo + hi) // 2
        if at(k) > 0:
            lo = k
        else:
            hi = k
    if lo < 0:
        return 0.0
    if hi > K:
        return float(math.ldexp(T_lo, K))
    return refine(g, math.ldexp(T_lo, lo), seen[lo], math.ldexp(T_lo, hi), seen[hi], rtol)


def refine(g, lo: float, g_lo: float, hi: float, g_hi: float, rtol: float = 1e-3) -> float:
    """The refinement of :func:`first_failure` on a bracket ``g(lo) = g_lo > 0 >= g_hi =
    g(hi)``, ``lo < hi``: secant steps, each followed by a probe ``0.9 rtol t`` on the other
    side, a bisection step whenever the previous step shrank the bracket by less than half
    or ``g_hi <= -1`` (no value to interpolate). Returns the end that passed once the
    bracket is within ``rtol`` relative [s]."""
    prev = np.inf
    while hi - lo > rtol * lo:
        w = hi - lo
        if w > 0.5 * prev or g_hi <= -1.0:
            t = 0.5 * (lo + hi)
        else:
            t = lo + g_lo * w / (g_lo - g_hi)
            t = min(max(t, lo + 0.01 * w), hi - 0.01 * w)
        prev = w
        gt = g(t)
        if gt > 0:
            lo, g_lo = t, gt
            probe = t + 0.9 * rtol * t
        else:
            hi, g_hi = t, gt
            probe = t - 0.9 * rtol * t
        if lo < probe < hi:
            gp = g(probe)
            if gp > 0:
                lo, g_lo = probe, gp
            else:
                hi, g_hi = probe, gp
    return float(lo)
