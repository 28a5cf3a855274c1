"""Starts as a user builds them: states with given errors at a target, their errors at
the closest path point (as the simulation starts), and the box that stays inside under
that change of target. No I/O; imports nothing of the envelope (``level`` uses it)."""

from __future__ import annotations

import numpy as np

from ..guidance import path_errors, ssa


def state_from_errors(law, path, s, s1, y1, e, z):
    """``(eta, nu)`` with the errors ``(s1, y1, e)`` and velocity error ``z`` at target
    ``s`` (vectorized): ``q = p(s) + R(psi_c) [s1, y1]``, ``psi = psi_c + psi_f``."""
    s1, y1, e = (np.asarray(a, float) for a in (s1, y1, e))
    p, psi_c, kappa = path.point(s), path.heading(s), path.curvature(s)
    psi_f = e + law.delta(y1)
    c, sn = np.cos(psi_c), np.sin(psi_c)
    eta = np.stack([p[..., 0] + c * s1 - sn * y1, p[..., 1] + sn * s1 + c * y1,
                    ssa(psi_c + psi_f)], axis=-1)
    r_d = law.yaw_rate(s1, y1, psi_f, kappa)[0]
    phi = np.stack([0 * s1 + law.u_d, 0 * s1 + law.v_d, r_d], axis=-1)
    return eta, phi + np.asarray(z, float)


def _closest_near(path, xy, hint, window: float):
    """Arc length of the closest path point to each row of ``xy`` within ``window`` [m] of
    ``hint`` (vectorized: a 41-point scan, then golden-section refinement)."""
    grid = hint[:, None] + np.linspace(-window, window, 41)[None, :]
    d2 = np.sum((path.point(path.wrap(grid)) - xy[:, None, :]) ** 2, axis=-1)
    j = np.argmin(d2, axis=1)
    step = 2 * window / 40
    lo, hi = grid[np.arange(len(j)), j] - step, grid[np.arange(len(j)), j] + step
    g = 0.618033988749895

    def f(s):
        return np.sum((path.point(path.wrap(s)) - xy) ** 2, axis=-1)

    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(50):  # one new point per step: the kept inner point is reused
        left = fa < fb
        lo, hi = np.where(left, lo, a), np.where(left, b, hi)
        new = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
        fn = f(new)
        a, b = np.where(left, new, b), np.where(left, a, new)
        fa, fb = np.where(left, fn, fb), np.where(left, fa, fn)
    return path.wrap(0.5 * (lo + hi))


def errors_at_closest(env, path, eta, nu, hint=None, window: float = 0.0):
    """``(s1, y1, psi_f, z)`` of states (rows of ``eta``, ``nu``) with the target at the
    closest path point, as the simulation starts it (vectorized :func:`start_errors`).
    ``hint``, ``window``: search only within ``window`` [m] of ``hint`` (default: the
    whole path, :meth:`pfctl.paths.Path.closest`)."""
    eta, nu = np.atleast_2d(np.asarray(eta, float)), np.atleast_2d(np.asarray(nu, float))
    s = (np.atleast_1d(path.closest(eta[:, :2])) if hint is None else
         _closest_near(path, eta[:, :2], np.asarray(hint, float), window))
    s1, y1, psi_f, _, kappa = path_errors(eta, s, path)
    r_d = env.law.yaw_rate(s1, y1, psi_f, kappa)[0]
    phi = np.stack([0 * s1 + env.law.u_d, 0 * s1 + env.law.v_d, r_d], axis=-1)
    return s1, y1, psi_f, nu - phi


def start_box(env, path, box: dict, targets: int = 8, margin: float = 1e-3,
              ratio=None) -> tuple[dict, float, float]:
    """A box in ``S_c`` shrunk so that every start a user builds from it is inside
    ``S_c`` as the simulation sees it. Returns ``(box, s1_factor, scale)``.

    A user places a start with the box's offsets at some target ``s`` (``s1`` included);
    the simulation takes the closest path point instead, where ``s1 = 0`` but the heading
    error and ``z_r = r - r_d`` differ (by about ``kappa s1`` and the ``s1`` terms of
    ``r_d``). The 64 corners of the box, at ``targets`` targets per curvature (away from
    segment ends), are rebuilt as states, re-errored at the closest point, and their
    largest ``V1`` must be at most ``(1 - margin) c`` (``V1`` is convex and the map
    near-affine on the box, so the maximum sits at a corner; the random starts of the
    tests check the interior). First ``s1_max`` alone is shrunk (bisection on its factor:
    a start's own ``s1`` is 0, so that axis costs the user least), then, if even
    ``s1_max = 0`` is too much, the whole box. ``ratio(s, X, window)``: the largest
    ``V1 / c`` of the starts ``X`` (rows ``s1, y1, e, z``) at targets ``s`` once
    re-errored (default: this module's maps, the law without current).
    """
    import itertools

    h = np.array([box["s1_max"], box["y1_max"], box["heading_error_max"],
                  *box["velocity_error_max"]])
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=6)))
    ss = []
    for kappa in env.curvatures:
        for j in np.flatnonzero(np.isclose(path.k, kappa)):
            L = float(path.seg_len[j])
            pad = min(2 * h[0] + 1.0, 0.25 * L)
            ss += list(path.s0[j] + pad + (L - 2 * pad) * (np.arange(targets) + 0.5)
                       / targets)
    s = np.repeat(np.asarray(ss, float), len(signs))
    S = np.tile(signs, (len(ss), 1))

    def base_ratio(s, X, window):
        eta, nu = state_from_errors(env.law, path, s, X[:, 0], X[:, 1], X[:, 2], X[:, 3:])
        err = errors_at_closest(env, path, eta, nu, hint=s, window=window)
        return float(np.max(env.V1(*err))) / env.level

    def worst(f, k):
        X = S * (k * h * np.r_[f, np.ones(5)])
        return (ratio or base_ratio)(s, X, 2 * h[0] + 1.0)

    ok = 1 - margin
    f, k = 1.0, 1.0
    if worst(1.0, 1.0) > ok:
        lo, hi = 0.0, 1.0
        if worst(0.0, 1.0) <= ok:
            for _ in range(8):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if worst(mid, 1.0) <= ok else (lo, mid)
        f = lo
        for _ in range(20):
            q = worst(f, k)
            if q <= ok:
                break
            k *= 0.999 * np.sqrt(ok / q)
        else:
            raise ValueError("envelope: no start box found (the closest-point map is not "
                             "near-affine on the box)")
    out = dict(box, s1_max=float(k * f * h[0]), y1_max=float(k * h[1]),
               heading_error_max=float(k * h[2]),
               velocity_error_max=[float(k * v) for v in h[3:]])
    return out, float(f), float(k)
