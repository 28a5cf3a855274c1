"""The force-bias observer of the current law (pfctl/bias.py, docs/theory.md sec. 9.11): its
error system against the closed form, the saturation, the weight beta_b of the strict
Lyapunov function, the V1 identity with a bias force by finite differences, the force bound,
and a closed loop with a constant injected body-frame force: removed exactly with the
observer, left without it (the mutation)."""

import copy

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pfctl import bias as bias_mod
from pfctl import current as cur
from pfctl.io.yamlspec import parse_yaml
from pfctl.simulate import build_loop


@pytest.fixture(scope="module")
def base(configs_dir):
    return parse_yaml((configs_dir / "current_circle.yaml").read_text())


@pytest.fixture(scope="module")
def loop(make_spec, base, config_design):
    return build_loop(make_spec(base), config_design("current_circle")[1])


def test_spec_gains_and_layout(loop, base):
    bo = loop.current_law.bias
    spec = base["design"]["bias_observer"]
    w = spec["bandwidth"]
    assert bo.enabled and (bo.l1, bo.l2) == (2 * w, w * w)
    np.testing.assert_allclose(bo.f0, spec["force_max"] * loop.vessel.tau_max, rtol=1e-15)
    assert loop.ix_obs.stop - loop.ix_obs.start == 10
    assert cur.STATE_NAMES[-6:] == bias_mod.STATE_NAMES and len(loop.ix_xc) == 11
    # the bandwidth tracks a bias turning at the yaw rate on the circle: 2 r/w << 1
    assert 2 * (base["guidance"]["u_d"] / base["path"]["radius"]) / w < 0.1


def test_error_system_closed_form(loop):
    """Plant M nu' = tau(t) - D(u) nu + f with f constant and an arbitrary tau(t); the
    observer from nu_hat = nu, b_hat = 0: e = nu - nu_hat = b t e^{-wt} and
    b_hat = b (1 - (1 + w t) e^{-wt}), b = M^-1 f (critically damped A_b, double pole -w),
    on any trajectory."""
    bo, ves = loop.current_law.bias, loop.vessel
    w = np.sqrt(bo.l2)
    ev = np.linalg.eigvals(bo.A)
    np.testing.assert_allclose(ev, [-w, -w], atol=1e-7)
    P = bo.P
    np.testing.assert_allclose(P @ bo.A + bo.A.T @ P, -np.eye(2), atol=1e-12)
    f = np.array([0.1, -0.05, 0.08]) * ves.tau_max
    b = ves.Minv @ f

    def tau(t):
        return np.array([2e5 * np.sin(0.03 * t), 1e5 * np.cos(0.05 * t), 3e6 * np.sin(0.02 * t)])

    def rhs(t, x):
        nu, nh, bh = x[:3], x[3:6], x[6:]
        nud = ves.Minv @ (tau(t) - ves.D(nu[0]) @ nu + f)
        a, c = bo.rates(ves, nu, nh, bh, tau(t))
        return np.concatenate([nud, a, c])

    nu0 = np.array([2.0, 0.1, 0.005])
    T = np.linspace(0, 120, 61)
    sol = solve_ivp(rhs, (0, 120), np.concatenate([nu0, nu0, 0 * nu0]), t_eval=T,
                    method="DOP853", rtol=1e-11, atol=1e-14)
    g = np.exp(-w * T)
    e_ref = b[:, None] * T * g
    bh_ref = b[:, None] * (1 - (1 + w * T) * g)
    scale = np.abs(b)[:, None]
    assert np.max(np.abs(sol.y[:3] - sol.y[3:6] - e_ref) / scale) < 1e-7
    assert np.max(np.abs(sol.y[6:] - bh_ref) / scale) < 1e-7
    # the observer's Lyapunov function: W_b' = -|xi_b|^2 along the error system
    e, gg = bo.error(sol.y[:3].T, sol.y[3:6].T, sol.y[6:].T, b)
    rates = np.array([rhs(t, x) for t, x in zip(T, sol.y.T)])
    W, Wd = bo.energy(e, gg, rates[:, :3] - rates[:, 3:6], -rates[:, 6:])
    np.testing.assert_allclose(Wd, -(np.sum(e * e, 1) + np.sum(gg * gg, 1)), rtol=1e-9,
                               atol=1e-15 * np.max(np.abs(Wd)))


def test_disabled_observer_is_frozen(loop):
    bo = bias_mod.BiasObserver(0.4, 0.04, (1.0, 1.0, 1.0), enabled=False)
    a, c = bo.rates(loop.vessel, np.ones(3), np.zeros(3), np.ones(3), np.ones(3))
    assert not a.any() and not c.any()


def test_saturation_properties():
    """Identity on |f| <= f0, |S| < f1 = 1.2 f0, C^1 at f0, slope in (0, 1], odd, and
    nonexpansive towards every bias it covers."""
    f0 = (3.0, 5.0, 7.0)
    bo = bias_mod.BiasObserver(0.4, 0.04, f0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-30, 30, (20000, 3))
    S = bo.saturate(x)
    inside = np.abs(x) <= f0
    np.testing.assert_array_equal(S[inside], x[inside])
    assert np.all(np.abs(S) <= bo.f1 * (1 + 1e-15)) and np.all(np.sign(S) == np.sign(x))
    np.testing.assert_array_equal(bo.saturate(-x), -S)
    h = 1e-6
    for i, r in enumerate(f0):  # slope 1 on both sides of f0, then in (0, 1)
        left = (bo.saturate(np.full(3, r)) - bo.saturate(np.full(3, r - h)))[i] / h
        right = (bo.saturate(np.full(3, r + h)) - bo.saturate(np.full(3, r)))[i] / h
        assert abs(left - 1) < 1e-6 and abs(right - 1) < 1e-5
        t = np.sort(rng.uniform(r, 10 * r, 2000))
        v = bo.saturate(np.outer(t, np.eye(3)[i]))[:, i]
        d = np.diff(v) / np.diff(t)
        assert np.all(d >= 0) and np.all(d[t[1:] < 2 * r] > 0) and np.all(d <= 1 + 1e-9)
    f = rng.uniform(-1, 1, (20000, 3)) * f0  # covered biases
    assert np.all(np.abs(f - S) <= np.abs(f - x) + 1e-12)


def test_beta_b_min_is_the_exact_threshold(loop):
    """M4 = [[b1, 0, -ax, 0], [0, lam, -az, -ab/2], [-ax, -az, beta, 0], [0, -ab/2, 0, beta_b]]
    (ax = (a_x + a_q k2)/2, az = a_z/2): positive definite above beta_b_min, singular at it,
    indefinite below (numbers of current_circle, R_y = 1000 m)."""
    law, ctrl = loop.current_law, loop.controller
    rc = cur.region_constants(ctrl, law, 1000.0, 100.0, cur.kappa_max(loop.path), 4000, 3)
    beta = 2 * cur.beta_min(rc, law.observer)
    ab = bias_mod.coupling_constant(ctrl, law.bias)
    bbm = bias_mod.beta_b_min(rc, law.observer.k2, beta, ab)
    ax, az = (rc.a_x + rc.a_q * law.observer.k2) / 2, rc.a_z / 2

    def lam_min(bb):
        M4 = np.array([[rc.b1, 0, -ax, 0], [0, rc.lam, -az, -ab / 2], [-ax, -az, beta, 0],
                       [0, -ab / 2, 0, bb]])
        D = np.diag(1 / np.sqrt(np.diag(M4)))  # scaled: the entries span 12 decades
        return np.linalg.eigvalsh(D @ M4 @ D)[0]

    assert lam_min(2 * bbm) > 0 and lam_min(0.99 * bbm) < 0
    assert abs(lam_min(bbm)) < 1e-6
    assert bias_mod.beta_b_min(rc, law.observer.k2, 0.5 * beta / 2, ab) == np.inf
    # coupling: |2 mu z^T P M^-1 (f - S(f_hat))| <= a_b |P^1/2 z| |M^-1 (f - f_hat)|
    rng = np.random.default_rng(1)
    n = 20000
    z = rng.normal(size=(n, 3)) * [0.5, 0.2, 0.01]
    f0 = np.asarray(law.bias.f0)
    f = rng.uniform(-1, 1, (n, 3)) * f0
    fh = rng.uniform(-3, 3, (n, 3)) * f0
    lhs = np.abs(2 * ctrl.mu * np.einsum("ki,ij,kj->k", z, ctrl.P @ loop.vessel.Minv,
                                         f - law.bias.saturate(fh)))
    Z = np.sqrt(np.einsum("ki,ij,kj->k", z, ctrl.P, z))
    rhs = ab * Z * np.linalg.norm((f - fh) @ loop.vessel.Minv.T, axis=1)
    assert np.all(lhs <= rhs * (1 + 1e-12))


def test_V1_identity_with_a_bias_force_by_finite_differences(loop):
    """V1_dot along the true motion of the nominal plant plus a constant force f (the
    exact dual-number rate V1_along, checked against a central difference of V1 along the
    field) equals the identity of sec. 9.11, V1_rate(..., f), with the term
    2 mu z^T P M^-1 (f - S(f_hat)); without that term it does not."""
    law, ctrl, path, ves = loop.current_law, loop.controller, loop.path, loop.vessel
    rng = np.random.default_rng(5)
    n = 400
    s = rng.uniform(0, path.length, n)
    hc = path.heading(s)
    nrm = np.stack([-np.sin(hc), np.cos(hc)], -1)
    q = path.point(s) + rng.uniform(-100, 100, (n, 1)) * nrm
    eta = np.column_stack([q, hc + rng.uniform(-1, 1, n)])
    nu = np.column_stack([rng.uniform(1.0, 2.6, n), rng.normal(0, 0.1, n),
                          rng.normal(0, 0.005, n)])
    qh = q + rng.normal(0, 3, (n, 2))
    Vh = rng.normal(0, 0.15, (n, 2))
    nh = nu + rng.normal(0, 0.01, (n, 3))
    f0 = np.asarray(law.bias.f0)
    bh = (rng.uniform(-2, 2, (n, 3)) * f0) @ ves.Minv.T  # inside and beyond saturation
    V_c = np.array([0.15, 0.26])
    f = np.array([0.1, -0.2, 0.15]) * f0

    def motion(X):
        e_, n_, s_ = X[:, :3], X[:, 3:6], X[:, 6]
        sig = cur.command(ctrl, law, e_, n_, s_, X[:, 7:9], X[:, 9:11], path,
                          nu_hat=X[:, 11:14], b_hat=X[:, 14:17])
        nud = (sig["tau_cmd"] - np.einsum("kij,kj->ki", ves.D(n_[:, 0]), n_) + f) @ ves.Minv.T
        c, sn = np.cos(e_[:, 2]), np.sin(e_[:, 2])
        etad = np.stack([c * n_[:, 0] - sn * n_[:, 1] + V_c[0],
                         sn * n_[:, 0] + c * n_[:, 1] + V_c[1], n_[:, 2]], -1)
        return sig, np.concatenate([etad, nud, sig["state_dot"]], -1)

    X = np.column_stack([eta, nu, s, qh, Vh, nh, bh])
    sig, Xd = motion(X)
    sig.update(eta_dot=Xd[:, :3], s_dot_applied=sig["s_dot"])
    exact = cur.V1_along(ctrl, law, sig, loop.error_rates(sig), Xd[:, 3:6], sig["s_dot"])

    def V1_at(h):
        return cur.V1(ctrl, law, motion(X + h * Xd)[0])

    h = 1e-3
    fd = (8 * (V1_at(h) - V1_at(-h)) - (V1_at(2 * h) - V1_at(-2 * h))) / (12 * h)
    ok = np.abs(sig["y1"]) > 1.0  # away from the kink of delta'' at y1 = 0
    scale = np.abs(exact) + 1e-3 * np.max(np.abs(exact))
    assert np.max((np.abs(fd - exact) / scale)[ok]) < 1e-4
    ident = cur.V1_rate(ctrl, law, sig, V_c, f)
    np.testing.assert_allclose(ident, exact, rtol=1e-8, atol=1e-9 * np.max(np.abs(exact)))
    wrong = cur.V1_rate(ctrl, law, {**sig, "f_u": 0 * sig["f_u"]}, V_c, 0 * f)
    assert np.max(np.abs(wrong - exact) / scale) > 1e-3


def test_bias_term_stays_within_its_share_of_capacity(loop):
    """However large the estimate, the force the law adds for it is -S(M b_hat), per axis
    below 1.2 force_max of the capacity (and exactly -M b_hat inside force_max)."""
    law, ctrl = loop.current_law, loop.controller
    off = copy.copy(law)
    object.__setattr__(off, "bias", bias_mod.BiasObserver(law.bias.l1, law.bias.l2,
                                                          law.bias.f0, enabled=False))
    rng = np.random.default_rng(8)
    n = 3000
    s = rng.uniform(0, loop.path.length, n)
    eta = np.column_stack([loop.path.point(s) + rng.normal(0, 20, (n, 2)),
                           loop.path.heading(s) + rng.normal(0, 0.3, n)])
    nu = np.column_stack([rng.uniform(1, 2.5, n), rng.normal(0, 0.1, n),
                          rng.normal(0, 0.005, n)])
    tmax = loop.vessel.tau_max
    fh = rng.uniform(-100, 100, (n, 3)) * law.bias.f0
    fh[: n // 3] *= 0.009  # inside f0
    bh = fh @ loop.vessel.Minv.T
    args = (eta, nu, s, eta[:, :2], np.zeros((n, 2)), loop.path)
    on = cur.command(ctrl, law, *args, nu_hat=nu, b_hat=bh, grad=False)
    no = cur.command(ctrl, off, *args, nu_hat=nu, b_hat=bh, grad=False)
    d = on["tau_cmd"] - no["tau_cmd"]
    assert np.all(np.abs(d) / tmax <= 1.2 * 0.3 * (1 + 1e-12))  # < in exact arithmetic
    np.testing.assert_allclose(d[: n // 3], -fh[: n // 3], rtol=1e-6,
                               atol=1e-9 * np.max(tmax))
    assert np.mean(np.abs(d) / tmax > 0.3) > 0.5  # the saturated branch is exercised


def pushed(loop, f):
    """``loop`` with the nominal plant pushed by a constant body-frame force ``f``
    (``M nu' = tau - D(u) nu + f``): the test plant."""

    class Pushed(type(loop)):
        def plant(self, nu, tau):
            return super().plant(nu, tau + f)

    new = copy.copy(loop)
    object.__setattr__(new, "__class__", Pushed)
    return new


@pytest.mark.slow
def test_constant_body_force_is_removed_at_steady_state(make_spec, base, config_design):
    """current_circle (0.3 m/s at 60 deg) with a constant push of (10, -10, 10) % of the
    capacity: with the bias observer |y1| -> 0 and M b_hat -> f; without it (the mutation
    enabled: false, the law of sec. 9.2) the offset stays."""
    design = config_design("current_circle")[1]
    out = {}
    for on in (True, False):
        d = copy.deepcopy(base)
        d["design"]["bias_observer"]["enabled"] = on
        lp = build_loop(make_spec(d), design)
        f = np.array([0.1, -0.1, 0.1]) * lp.vessel.tau_max
        lp = pushed(lp, f)
        X0 = lp.initial_state(np.array([-650.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0]))
        lp = lp.started(X0[None])
        T = np.arange(0.0, 900.0 + 1e-9, 2.0)
        sol = solve_ivp(lp.rhs, (0, 900), X0, t_eval=T, method="DOP853", rtol=1e-8,
                        atol=1e-9)
        X = sol.y.T
        q = X[:, :2]
        y1 = np.linalg.norm(q - lp.path.point(lp.path.closest(q)), axis=1)
        tail = T >= 600
        fh = X[-1, lp.ix_obs][7:] @ lp.vessel.M.T
        out[on] = (float(np.max(y1[tail])), fh, f)
    y_on, fh, f = out[True]
    y_off = out[False][0]
    assert y_on < 1e-2, y_on
    assert y_off > 0.5, y_off
    np.testing.assert_allclose(fh, f, rtol=1e-4)


def test_shipped_compensating_configs_use_the_bias_observer(configs_dir):
    """current_circle.yaml and sweep_current's compensating variant switch it on
    explicitly (not only by the default)."""
    cc = parse_yaml((configs_dir / "current_circle.yaml").read_text())
    assert cc["design"]["bias_observer"]["enabled"] is True
    sw = parse_yaml((configs_dir / "sweep_current.yaml").read_text())
    comp = sw["variants"]["controller"]["compensating"]
    assert comp["simulation.law"] == "feedforward_current"
    assert comp["design.bias_observer.enabled"] is True
