"""The rigorous cell bound (pfctl/envelope/interval.py, docs/theory.md sec. 6.10.2a):
interval arithmetic that encloses, the law on intervals equal to the law at points, the
enclosure against dense sampling, and branch and bound at and above the level."""

from __future__ import annotations

import numpy as np
import pytest

from pfctl import envelope as E
from pfctl.envelope import interval as IV


@pytest.fixture(scope="module")
def pc(config_design):
    spec, design = config_design("paper_circle")
    ves, path, law, al = E.built(spec)
    m = E._model(design, ves, law, al)
    c = E.compute(design, ves, path, law, al).level
    return dict(m=m, c=c, kappa=float(path.k[0]), law=law)


def _rand_iv(rng, n, lo=-3.0, hi=3.0, width=1.0):
    a = rng.uniform(lo, hi, n)
    return IV.Iv(a, a + rng.uniform(0, width, n))


def _inside(rng, x, k=64):
    return x.lo[None] + rng.random((k,) + x.lo.shape) * (x.hi - x.lo)[None]


def test_interval_operations_enclose():
    """Every operation's result contains the operation on every point of its inputs."""
    rng = np.random.default_rng(1)
    x, y = _rand_iv(rng, 500), _rand_iv(rng, 500)
    pos = _rand_iv(rng, 500, 0.2, 3.0)
    unit = _rand_iv(rng, 500, -0.95, 0.5, 0.4)
    X, Y, Pp, U = (_inside(rng, v) for v in (x, y, pos, unit))
    cases = [(x + y, X + Y), (x - y, X - Y), (x * y, X * Y), (x / pos, X / Pp),
             (2.5 - x, 2.5 - X), (x**2, X**2), (x**3, X**3), (np.cos(x * 3.0), np.cos(3 * X)),
             (np.sin(x * 3.0), np.sin(3 * X)), (np.arcsin(unit), np.arcsin(U)),
             (np.sqrt(pos), np.sqrt(Pp)), (IV._sinc(0.5 * x), np.sinc(0.5 * X / np.pi)),
             (IV._dsinc(0.5 * x), IV._dsinc_pt(0.5 * X))]
    for k, (iv, pts) in enumerate(cases):
        assert np.all(pts >= iv.lo[None]) and np.all(pts <= iv.hi[None]), k
    # the extrema inside an interval are found, not only the end points
    c = np.cos(IV.Iv(np.array([-0.1, 3.0]), np.array([0.1, 3.3])))
    assert c.hi[0] >= 1.0 and c.lo[1] <= -1.0
    endpoints_only = np.maximum(np.cos(-0.1), np.cos(0.1))
    assert endpoints_only < 1.0  # a cos by its end points would miss the maximum


def test_the_law_on_intervals_is_the_law(pc):
    """At degenerate intervals (points) the enclosures equal thrust_bound_at (the law's own
    force split), on both sides of y1 = 0."""
    rng = np.random.default_rng(2)
    n = 300
    s1, y1, e = rng.uniform(-12, 12, n), rng.uniform(-12, 12, n), rng.uniform(-0.12, 0.12, n)
    A0, b = E.thrust_bound_at(pc["m"], s1, y1, e, pc["kappa"])
    for side in (1.0, -1.0):
        k = np.sign(y1) == side
        a2, b2 = IV.cell_bound(pc["m"], IV.Iv(s1[k]), IV.Iv(y1[k]), IV.Iv(e[k]), pc["kappa"],
                               side)
        assert np.allclose(a2, A0[k], rtol=1e-11, atol=1e-12 * A0.max())
        assert np.allclose(b2, b[k], rtol=1e-11, atol=1e-12 * b.max())


def test_enclosure_against_dense_sampling_and_a_halved_box(pc):
    """Random cells of the grid's size in the set: 200 points each stay inside the
    enclosure; the enclosure of the half-width box (a mutation: a 'Lipschitz constant'
    halved) is exceeded by some point of the full cell."""
    m, law, c = pc["m"], pc["law"], pc["c"]
    rng = np.random.default_rng(3)
    r = np.sqrt(2 * c)
    h = np.array([r, r, np.sqrt(law.gamma) * r]) * 2 / 40  # the 41-grid's cell
    n = 400
    lo = rng.uniform(-0.55, 0.55, (n, 3)) * np.array([r, r, np.sqrt(law.gamma) * r])
    lo[:, 1] = np.abs(lo[:, 1])  # side +
    hi = lo + h
    A0, beta = IV.cell_bound(m, IV.Iv(lo[:, 0], hi[:, 0]), IV.Iv(lo[:, 1], hi[:, 1]),
                             IV.Iv(lo[:, 2], hi[:, 2]), pc["kappa"], 1.0)
    mid, q = 0.5 * (lo + hi), 0.25 * h
    A0h, betah = IV.cell_bound(m, *(IV.Iv(mid[:, j] - q[j], mid[:, j] + q[j]) for j in range(3)),
                               pc["kappa"], 1.0)
    k = 200
    pts = lo[None] + rng.random((k, n, 3)) * h
    a_pt, b_pt = E.thrust_bound_at(m, pts[..., 0].ravel(), pts[..., 1].ravel(),
                                   pts[..., 2].ravel(), pc["kappa"])
    a_pt, b_pt = a_pt.reshape(k, n, -1), b_pt.reshape(k, n, -1)
    assert np.all(a_pt <= A0[None]) and np.all(b_pt <= beta[None])
    assert np.any(a_pt > A0h[None]) or np.any(b_pt > betah[None])


def test_branch_and_bound_at_and_above_the_level(pc):
    """The level of paper_circle is proven; twice the level is not (the sampled recheck
    saturates there, sec. 6.10.6), and a single pass without bisection does not prove the
    level (the bisection is what makes the enclosure tight)."""
    m, c, k = pc["m"], pc["c"], pc["kappa"]
    ok = IV.certify(m, c, k, 41, 1 - E.SAT_RTOL)
    assert ok["certified"] and np.all(ok["bound"] < 1 - E.SAT_RTOL)
    # twice the level: sampled points of the set where the law's bound is at or above the
    # limit, so no sound enclosure proves it at any depth; one round of bisection (the
    # loop's split, keep and final pass) still refuses it, its bound above every sample.
    # (Not at the default depth 3: there ~700 000 cells stay at the limit, 17 s CPU.)
    two_samples = _sampled_bound(m, pc["law"], 2 * c, k)
    assert two_samples.max() >= 1 - E.SAT_RTOL
    two = IV.certify(m, 2 * c, k, 41, 1 - E.SAT_RTOL, max_depth=1)
    assert not two["certified"] and two["left"] > 0
    assert np.all(two["bound"] >= two_samples)
    assert not IV.certify(m, c, k, 41, 1 - E.SAT_RTOL, max_depth=0)["certified"]
    # the proven bound dominates the sampled maximum of the controller's own command
    env_bound = ok["bound"].max()
    assert env_bound >= 0.885
    assert np.all(ok["bound"] >= _sampled_bound(m, pc["law"], c, k))


def _sampled_bound(m, law, c, kappa, n=100_000, seed=7):
    """``max (|f0_i| + rho beta_i) / f_max_i`` (thrust_bound_at, the law's own split) over
    uniform points of ``S_c`` in the grid's coordinates ``xi`` (``|xi| < 1``; a lower bound
    of the sup that certify encloses)."""
    xi = np.random.default_rng(seed).uniform(-1, 1, (n, 3))
    d2 = np.sum(xi**2, axis=1)
    xi, d2 = xi[d2 < 1], d2[d2 < 1]
    r = np.sqrt(2 * c)
    A0, beta = E.thrust_bound_at(m, r * xi[:, 0], r * xi[:, 1],
                                 np.sqrt(law.gamma) * r * xi[:, 2], kappa)
    rho = np.sqrt(c * (1 - d2) / m.ctrl.mu)[:, None]
    return ((A0 + rho * beta) / m.f_max).max(axis=0)


def test_one_dual_pass_of_four_tangents_is_four_passes(pc):
    """interval.cell_bound's four tangents in one dual pass give bitwise the enclosures of
    four separate passes (the form before the merge), on random boxes of both sides."""
    m, law = pc["m"], pc["law"]
    D = IV.ad.Dual
    rng = np.random.default_rng(11)
    for side in (-1.0, 1.0):
        lo = rng.uniform(0.0, 20.0, (300, 3)) * np.array([1.0, side, 0.01])
        lo[:, 0] -= 10.0
        hi = lo + rng.uniform(0.01, 1.0, (300, 3)) * np.array([1.0, 1.0, 0.01])
        lo[:, 1], hi[:, 1] = np.minimum(lo[:, 1], hi[:, 1]), np.maximum(lo[:, 1], hi[:, 1])
        s1, y1, e = (IV.Iv(lo[:, j], hi[:, j]) for j in range(3))
        kappa = 1 / 300
        got = IV.cell_bound(m, s1, y1, e, kappa, side)
        psi_f = e + IV._delta(law, y1, side)[0]
        r_d, sd, _, dy = IV._yaw_rate(law, s1, y1, psi_f, kappa, side)
        cf, sf = IV.ad.cos(psi_f), IV.ad.sin(psi_f)
        ds1 = -sd * (1 - kappa * y1) + law.u_d * cf - law.v_d * sf
        dy1 = -kappa * sd * s1 + law.u_d * sf + law.v_d * cf
        dpsi = r_d - kappa * sd
        g0 = IV._yaw_rate(law, D(s1, ds1), D(y1, dy1), D(psi_f, dpsi), kappa, side)[0].der
        zero, one = IV.Iv(0.0 * s1.lo), IV.Iv(1.0 + 0.0 * s1.lo)
        r = [IV._yaw_rate(law, *(D(x, one if i == j else zero) for i, x in
                                 enumerate((s1, y1, psi_f))), kappa, side)[0].der
             for j in range(3)]
        g = (r[0] * cf + r[1] * sf, -1.0 * (r[0] * sf) + r[1] * cf, r[2])
        e_ = psi_f - IV._delta(law, y1, side)[0]
        gy = y1 - e_ * dy / law.gamma
        L = (s1 * cf + gy * sf, -1.0 * (s1 * sf) + gy * cf, e_ / law.gamma)
        ref = IV.assemble(m, r_d, g0, g, L)
        assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])


def test_point_times_interval_is_the_four_product_form():
    """Iv * point (two products) against Iv * Iv(point) (the four-product form): bitwise."""
    rng = np.random.default_rng(12)
    x = _rand_iv(rng, 1000)
    for p in (2.5, -0.75, 0.0, rng.normal(size=1000)):
        a, b = x * p, x * IV.Iv(np.asarray(p, float) + 0.0 * x.lo)
        assert np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
        assert np.array_equal((p * x).lo, a.lo)
