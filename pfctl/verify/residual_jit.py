"""The residual-level search of :func:`pfctl.verify.lyapunov.residual_level` compiled
(numba), for the sweep's workers, where a scenario asks for it ~16 times (the nested
levels) and numpy's per-call overhead was most of its cost.

The same arithmetic as the vectorized search, element by element and in the same order
(the rays' ``cos, sin`` products are the reference's own arrays; the refinement stages'
angles and their ``cos, sin`` are computed the same way), so the level is the same to the
last bit (``tests/test_residual_level.py`` checks it on random and on the sweep's
inputs). Used only where numba is already loaded in the process (:func:`active`: the
compiled sweep engine's workers), so that a single ``pfctl verify`` does not import it.
"""

from __future__ import annotations

import sys
from math import cos, sin

import numpy as np

from ..kernel_jit import available, jit


def active() -> bool:
    """True when the compiled search is used: numba is available and already imported
    in this process."""
    return "numba" in sys.modules and available()


@jit
def _level(k_cs, k_s, k_c, k_x, k_z, c, s, cs, c2, s2):
    v = k_s * s + k_c * c
    rho = (v if v > 0.0 else 0.0) / (1.0 - k_cs * cs)
    return rho * rho * (k_x * c2 + k_z * s2)


@jit
def search(k_cs, k_s, k_c, k_x, k_z, c, s, th, cs, c2, s2, coarse, stages, u):
    """The vectorized search of ``residual_level`` for the rescaled coefficients
    (``k_cs = a1 / sqrt(b1 lam)``, ...) on the rays ``c, s, th, cs, c2, s2`` and the
    stage grid ``u``; first maxima as ``np.argmax`` takes them (finite inputs)."""
    n = c.size
    if coarse > 1 and (n - 1) % coarse == 0:
        jc, bc = 0, -1.0
        for i in range(0, n, coarse):
            v = _level(k_cs, k_s, k_c, k_x, k_z, c[i], s[i], cs[i], c2[i], s2[i])
            if v > bc or i == 0:
                jc, bc = i, v
        i0, i1 = max(jc - coarse, 0), min(jc + coarse, n - 1) + 1
    else:
        i0, i1 = 0, n
    j, best = i0, -1.0
    for i in range(i0, i1):
        v = _level(k_cs, k_s, k_c, k_x, k_z, c[i], s[i], cs[i], c2[i], s2[i])
        if v > best or i == i0:
            j, best = i, v
    lo, hi = th[max(j - 1, 0)], th[min(j + 1, n - 1)]
    points = u.size
    g = np.empty(points)
    for _ in range(stages):
        k, bk = 0, -1.0
        for m in range(points):
            g[m] = lo + (hi - lo) * u[m]
            cg, sg = cos(g[m]), sin(g[m])
            v = _level(k_cs, k_s, k_c, k_x, k_z, cg, sg, cg * sg, cg * cg, sg * sg)
            if v > bk or m == 0:
                k, bk = m, v
        if bk > best:
            best = bk
        lo, hi = g[max(k - 1, 0)], g[min(k + 1, points - 1)]
    return best


def warm() -> None:
    """Load (or compile, once per source change) the search into this process."""
    if available():
        r = np.linspace(0.0, 1.0, 21)
        search(0.1, 1.0, 1.0, 1.0, 1.0, r, r, r, r, r, r, 10, 1, np.linspace(0, 1, 5))
