"""Dense check of the cell bound of :func:`pfctl.envelope.level._grid_bound` (docs/theory.md
sec. 6.10.2, "what remains"): random points inside every kept cell against the cell's
bound (largest vertex value plus the Lipschitz margin). No I/O.

``used`` is ``(F(point) - max_vertices F) / margin`` over all points and cells: the bound
holds on the sample iff ``used <= 1``; a margin scaled by ``k`` (e.g. the safety factor
halved, ``k = 1/2``) fails on the sample iff ``used > k``.
"""

from __future__ import annotations

import numpy as np

from .level import Y1_SIDE, _cell_bound, thrust_bound_at


def dense_check(m, c: float, kappa: float, n: int = 41, per_cell: int = 8,
                seed: int = 0) -> dict:
    """Sample ``per_cell`` uniform points in every cell of the ``n``-grid that meets the
    unit ball (both ``y1`` halves) and compare ``|f0_i|`` and ``beta_i`` (per unit of
    ``f_max_i``) with their cell bounds. Returns ``used`` (see the module docstring),
    ``violations`` (points above the bound), ``points`` and, per function, ``used_A0``,
    ``used_beta``."""
    law = m.ctrl.kin
    rng = np.random.default_rng(seed)
    r = np.sqrt(2.0 * c)
    xs = np.linspace(-1.0, 1.0, n)
    half = np.linspace(0.0, 1.0, n // 2 + 1)
    out = dict(used_A0=-np.inf, used_beta=-np.inf, violations=0, points=0)
    for side in (-1.0, 1.0):
        ys = side * half
        S, Y, E = np.meshgrid(xs, ys, xs, indexing="ij")
        A0, beta = thrust_bound_at(m, r * S.ravel(), r * Y.ravel() + side * Y1_SIDE,
                                   np.sqrt(law.gamma) * r * E.ravel(), kappa)
        shape = S.shape + (len(m.f_max),)
        nodes = dict(A0=A0.reshape(shape) / m.f_max, beta=beta.reshape(shape) / m.f_max)
        lo = [np.where(v[:-1] * v[1:] <= 0, 0.0, np.minimum(v[:-1]**2, v[1:]**2))
              for v in (xs, ys)]
        d2 = lo[0][:, None, None] + lo[1][None, :, None] + lo[0][None, None, :]
        cells = np.argwhere(d2 < 1.0)
        idx = np.repeat(cells, per_cell, axis=0)
        u = rng.random(idx.shape)
        axes = (xs, ys, xs)
        pt = [axes[k][idx[:, k]] + u[:, k] * (axes[k][idx[:, k] + 1] - axes[k][idx[:, k]])
              for k in range(3)]
        a_pt, b_pt = thrust_bound_at(m, r * pt[0], r * pt[1] + side * Y1_SIDE,
                                     np.sqrt(law.gamma) * r * pt[2], kappa)
        vals = dict(A0=a_pt / m.f_max, beta=b_pt / m.f_max)
        for name in ("A0", "beta"):
            bound, margin = _cell_bound(nodes[name])
            i = (idx[:, 0], idx[:, 1], idx[:, 2])
            vmax, mg = bound[i] - margin[i], margin[i]
            used = (vals[name] - vmax) / np.maximum(mg, 1e-300)
            used = np.where(vals[name] <= vmax, -np.inf, used)  # at or below a vertex value
            out["used_" + name] = max(out["used_" + name], float(np.max(used)))
            out["violations"] += int(np.sum(vals[name] > bound[i]))
        out["points"] += len(idx)
    out["used"] = max(out["used_A0"], out["used_beta"])
    return out
