"""The certificates' period search (pfctl/design/scan.py) and the grid maxima with lazy
exact norms (pfctl/design/gridnorms.py), docs/theory.md sec. 10.5.

Independent references: the plain scan up from ``T_lo`` by factors of two that the ladder
search replaced (written out here), and every norm computed (``check(..., every_norm=True)``
and ``np.linalg.norm(M, 2)``); the results must be the same floats.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfctl.design import gridnorms, lag, sampled, scan


def plain_scan(margin, T_lo=1e-3, T_hi=1e3, rtol=1e-3):
    """The scan of every ladder period up from ``T_lo`` (pfctl before the ladder search)."""
    def g(T):
        v = float(margin(T))
        return v if np.isfinite(v) else -1.0

    g_lo = g(T_lo)
    if g_lo <= 0:
        return 0.0
    lo, hi = T_lo, T_lo * 2.0
    g_hi = g(hi)
    while g_hi > 0:
        lo, g_lo = hi, g_hi
        hi = hi * 2.0
        if hi > T_hi:
            return float(lo)
        g_hi = g(hi)
    return scan.refine(g, lo, g_lo, hi, g_hi, rtol)


def _smooth(root, kink=2.0):
    """A smooth margin with one sign change at ``root`` [s], ``-inf`` beyond ``kink root``
    (the centre matrix no longer Schur)."""
    def margin(T):
        if T >= kink * root:
            return -np.inf
        return math.tanh(3.0 * (1.0 - T / root)) * math.sqrt(T)
    return margin


@pytest.mark.parametrize("root", [1.3e-3, 0.0137, 0.1, 3.7, 7.8, 13.2, 250.0, 999.0])
@pytest.mark.parametrize("start", [None, 1e-3, 0.05, 7.8, 40.0, 900.0])
def test_ladder_search_lands_where_the_plain_scan_does(root, start):
    """One sign change: the same bracket as the plain scan, so the same float, from any
    start, in fewer evaluations than the scan whenever the root is far above ``T_lo``."""
    calls: dict = {"plain": [], "ladder": []}

    def counted(key):
        def margin(T):
            calls[key].append(T)
            return _smooth(root)(T)
        return margin

    ref = plain_scan(counted("plain"))
    got = scan.first_failure(counted("ladder"), 1e-3, 1e3, 1e-3, start=start)
    assert got == ref
    assert got > 0 and _smooth(root)(got) > 0
    if root < 999.0:  # a failure within rtol above
        assert _smooth(root)(got * (1 + 1e-3)) <= 0
    if start is None and root >= 1.0:  # 4-5 ladder periods instead of 13-21
        assert len(calls["ladder"]) <= len(calls["plain"]) - 8


def test_ladder_ends_and_a_failing_T_lo():
    assert scan.first_failure(lambda T: -1.0) == 0.0
    assert scan.first_failure(lambda T: 1.0) == math.ldexp(1e-3, 19)  # 524.288 s <= 1e3 s
    assert scan.first_failure(lambda T: 1.0, T_lo=0.01) == math.ldexp(0.01, 16)
    assert scan.first_failure(lambda T: np.nan, start=1.0) == 0.0  # non-finite = failing


def test_two_sign_changes_return_a_certified_period():
    """Two certified intervals ([1e-3, 0.05) and [0.2, 5)): the search lands at the end of
    one of them, never on a failing period, and every period it looked at below its result
    passed, every one above failed (what sec. 10.5 states; the plain scan would stop at
    0.05)."""
    def margin(T):
        return -1.0 if 0.05 <= T < 0.2 or T >= 5.0 else 1.0

    seen: list = []

    def logged(T):
        v = margin(T)
        seen.append((T, v))
        return v

    got = scan.first_failure(logged, start=1.0)
    assert margin(got) > 0
    assert abs(got - 5.0) <= 1e-3 * 5.0
    assert all(v > 0 for T, v in seen if T <= got)
    assert all(v <= 0 for T, v in seen if T > got)
    assert plain_scan(margin) < 0.06


@pytest.mark.parametrize("k", range(0, 20))
def test_ladder_index_at_and_between_ladder_periods(k):
    T = math.ldexp(1e-3, k)
    assert scan.ladder_index(T, 1e-3, 19) == k
    assert scan.ladder_index(T * (1 - 1e-12), 1e-3, 19) == max(k - 1, 0)
    assert scan.ladder_index(T * 1.999, 1e-3, 19) == k
    assert scan.ladder_top(1e-3, 1e3) == 19 and scan.ladder_top(1.0, 1.5) == 1


def test_very_large_and_small_starts_clip_to_the_ladder():
    """``T / T_lo`` overflowed for ``start = 1e306`` (OverflowError in ``floor``)."""
    assert scan.ladder_index(1e306, 1e-3, 19) == 19
    assert scan.ladder_index(1e-310, 1e-3, 19) == 0
    for start in (1e306, 1.7e308, 1e-310):
        assert scan.first_failure(_smooth(7.8), start=start) == plain_scan(_smooth(7.8))


def test_a_failing_T_lo_alone_does_not_give_zero():
    """0.0 only if no ladder period the search visits passes: from the middle of the
    ladder it finds the pass above a failing ``T_lo``."""
    def margin(T):
        return -1.0 if T < 2e-3 else 10.0 - T

    assert plain_scan(margin) == 0.0
    T = scan.first_failure(margin)
    assert margin(T) > 0 and margin(T * (1 + 1e-3)) <= 0
    assert scan.first_failure(lambda T: -1.0) == 0.0


def test_lazy_upper_bounds_hold_and_are_needed():
    """``LazyNorms.up`` bounds every row's exact norm (a smooth stack with a spike); the
    coarse norm alone (no Frobenius term) does not, so the term is needed."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 400)
    base = rng.normal(size=(6, 6))
    M = base + np.sin(7 * t)[:, None, None] * rng.normal(size=(6, 6))
    M[233] += 0.3 * rng.normal(size=(6, 6))
    ln = gridnorms.LazyNorms(M, 25)
    exact = np.linalg.norm(M, 2, axis=(1, 2))
    assert np.all(ln.up >= exact * (1 - 1e-12))
    coarse = np.unique(np.r_[np.arange(0, 400, 25), 399])
    nearest = coarse[np.abs(coarse[None, :] - np.arange(400)[:, None]).argmin(axis=1)]
    assert np.any(exact > exact[nearest] * (1 + 1e-3))  # the mutation would be unsound


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mixes", [False, True])
def test_line_maxima_equal_every_norm_bit_for_bit(seed, mixes):
    rng = np.random.default_rng(seed)
    n, t = 1001, np.linspace(0.0, 1.0, 1001)
    A0, A1, A2 = rng.normal(size=(3, 6, 6)) * 0.4
    Ms = A0 + t[:, None, None] * A1 + np.cos(5 * t)[:, None, None] * A2
    Ml = Ms[:-1] + 1e-3 * A2 if mixes else None
    Mh = Ms[1:] - 1e-3 * A1 if mixes else None
    extra = 1e-4 * (1 + np.sin(3 * t[:-1])) ** 2
    lazy = gridnorms.line_maxima(Ms, Ml, Mh, extra)
    full = gridnorms.line_maxima(Ms, Ml, Mh, extra, step=n)
    assert lazy == full
    rho = np.linalg.norm(Ms, 2, axis=(1, 2))
    assert lazy[1] == int(np.argmax(rho)) and abs(lazy[0] - rho.max()) <= 1e-12


@pytest.mark.parametrize("row", [0, 500, 507, 1000])
@pytest.mark.parametrize("value", [np.nan, np.inf, 1e200])
def test_line_maxima_keep_a_non_finite_norm(row, value):
    """A nan / inf norm (or one whose ``M^T M`` overflows) on a coarse or a fine row, or a
    nan in the cover, makes a maximum non-finite, lazily and with every norm; before, the
    lazy maxima skipped it (nan meant "not computed") and ``check`` dropped it."""
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, 1001)
    Ms = rng.normal(size=(4, 4)) + t[:, None, None] * rng.normal(size=(4, 4))
    Ms[row, 0, 0] = value
    extra = np.full(1000, 1e-3)
    for step in (gridnorms.COARSE_STEP, 1001):
        with np.errstate(invalid="ignore", over="ignore"):
            rho, _, cover = gridnorms.line_maxima(Ms, None, None, extra, step)
        assert not (np.isfinite(rho) and np.isfinite(cover)), step
    e2 = np.full(1000, 1e-3)
    e2[min(row, 998)] = np.nan
    Ms[row, 0, 0] = 0.0
    for step in (gridnorms.COARSE_STEP, 1001):
        assert not np.isfinite(gridnorms.line_maxima(Ms, None, None, e2, step)[2]), step


@pytest.mark.parametrize("value", [np.nan, np.inf])
@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_check_with_a_non_finite_row_certifies_nothing(circle, value, delay):
    """A gain row ``K_s`` with a nan / inf entry (so ``Psi`` and the cover's norms there are
    not finite) gives margin ``-inf``, with lazy norms and with every norm."""
    from dataclasses import replace

    _, design, ves, _, _ = circle
    mo = sampled.models(design, ves)
    assert sampled.check(design, ves, 0.1, delay, prepared=mo).margin > 0
    for row in (500, 507):
        As, Bs, Ks = mo.lines[0]
        Ks = Ks.copy()
        Ks[row, 0, 0] = value
        bad = replace(mo, lines=((As, Bs, Ks),) + mo.lines[1:], norms=())
        for every in (False, True):
            with np.errstate(invalid="ignore", over="ignore"):
                c = sampled.check(design, ves, 0.1, delay, prepared=bad, every_norm=every)
            assert c.margin == -np.inf and c.rho_bound == np.inf, (row, every)


@pytest.mark.parametrize("T, delay", [(0.1, 0.0), (0.1, 0.1), (3.6, 3.6), (3.47, 3.47),
                                      (7.8, 0.0), (13.2, 0.0), (2.0, 0.35), (0.5, 1.2)])
def test_check_with_lazy_norms_is_the_full_check(circle, T, delay):
    _, design, ves, _, _ = circle
    mo = sampled.models(design, ves)
    a = sampled.check(design, ves, T, delay, prepared=mo)
    b = sampled.check(design, ves, T, delay, prepared=mo, every_norm=True)
    for f in ("margin", "rho_grid", "rho_bound", "spectral_radius", "worst_p"):
        assert getattr(a, f) == getattr(b, f), f


def test_summary_tmax_is_the_plain_scans_and_certified(circle):
    """design's ``T_max`` values (searched from the previous one's result) are those of the
    plain scan from 1 ms, pass the certificate, and the period ``rtol`` above fails."""
    _, design, ves, kin, kappas = circle
    out = sampled.summary(design, ves, kin, kappas)
    mo = sampled.models(design, ves)
    lin = sampled.local_models(design, ves, kin, kappas)
    for key, d_of in (("no_delay", lambda T: 0.0), ("one_sample", lambda T: T)):
        def vel(T, d_of=d_of):
            return sampled.check(design, ves, T, d_of(T), prepared=mo, spectral=False).margin

        def loc(T, d_of=d_of):
            return 1.0 - sampled.local_radius(design, ves, kin, kappas, T, d_of(T),
                                              prepared=lin)

        for part, g in (("velocity", vel), ("local", loc)):
            T = out[f"T_max_{key}_{part}"]
            assert T == plain_scan(g), (key, part)
            assert g(T) > 0 and g(T * (1 + 1e-3)) <= 0, (key, part)


def test_lag_T_vel_is_certified_by_the_margin_solves_own_X(circle):
    """The confirmation of ``T_vel`` without a further solve: the margin solve's ``X`` at
    ``T_vel`` passes the solver-free recheck, and the LMI of ``velocity_certificate`` is
    feasible there too (what the confirmation used to solve)."""
    from pfctl.design.lmi_direct import common_lyapunov_margin

    _, design, ves, _, _ = circle
    mo = lag.vertex_models(design, ves)
    T = lag.velocity_t_max(mo, lag.unstable_velocity(design, ves))
    _, s, X, _ = common_lyapunov_margin(lag.vertex_matrices(mo, T), lag.LAG_DECAY)
    assert s is not None and s > 0
    assert lag.velocity_margin(mo, T, X) > 0
    assert lag.velocity_certificate(mo, T)[0] > 0
    _, s_up, _, _ = common_lyapunov_margin(lag.vertex_matrices(mo, T * (1 + 2e-3)),
                                           lag.LAG_DECAY)
    assert s_up is not None and s_up <= 0
