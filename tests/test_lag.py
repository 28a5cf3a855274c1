"""The thruster-lag certificate (pfctl/design/lag.py, pfctl/verify/lag.py, docs/theory.md
sec. 6.9).

Independent checks: the augmented velocity loop is rebuilt here in SI from the vessel's
``A(p)``, ``M^-1 B_u`` and the recorded corner gains (not through the scaled models), and its
eigenvalues are computed on dense ``p`` and ``T`` grids; the whole loop with the lag is
linearized from the real closed loop (``ClosedLoop.rhs`` with the shaft-speed states, the
quadratic thrust curve and the allocation) by central differences at the path, so the
reduction of sec. 6.9 (a first-order lag on the force, ``2 K |n0|`` cancelling) is tested,
not assumed.
"""

from __future__ import annotations

import numpy as np
import pytest

from pfctl.design import lag, sampled, scan
from pfctl.io.yamlspec import spec_from_mapping
from pfctl.simulate import build_loop

from conftest import run_edited_config as _run

pytestmark = pytest.mark.slow  # designs and end-to-end runs


@pytest.fixture(scope="module")
def tmax(circle):
    _, design, ves, kin, kappas = circle
    return lag.t_max(design, ves, kin, kappas)


def _K_of_p(design, p):
    v = design.vertices[:, 0]
    K_lo, K_hi = design.K[np.argmin(v)], design.K[np.argmax(v)]
    lam = (np.clip(p, v.min(), v.max()) - v.min()) / (v.max() - v.min())
    return (1 - lam) * K_lo + lam * K_hi


def _abscissa_velocity(design, ves, T, ps):
    """Largest real part of the eigenvalues of [[A(p), M^-1 B_u], [K(p)/T, -I/T]]."""
    out = -np.inf
    B = np.linalg.solve(ves.M, ves.B_u)
    for p in ps:
        Acl = np.block([[ves.A(p), B], [_K_of_p(design, p) / T, -np.eye(3) / T]])
        out = max(out, float(np.linalg.eigvals(Acl).real.max()))
    return out


def test_velocity_abscissa_crosses_zero_above_T_lag_max_only(circle, tmax):
    _, design, ves, _, _ = circle
    p_min, p_max = design.p_range
    ps = np.linspace(p_min, p_max, 241)
    T_vel = tmax["velocity"]
    below = np.geomspace(1e-2, T_vel, 40)
    assert all(_abscissa_velocity(design, ves, T, ps) < 0 for T in below)
    # above it the frozen loop loses stability, within 5 % (the common X is nearly tight)
    above = np.linspace(T_vel, 1.05 * T_vel, 11)[1:]
    assert max(_abscissa_velocity(design, ves, T, ps) for T in above) > 0
    # and the certified decay at T_vel is positive, at 1.01 T_vel not (the LMI fails)
    mo = lag.vertex_models(design, ves)
    assert lag.velocity_certificate(mo, T_vel)[0] > 0
    assert lag.velocity_certificate(mo, 1.01 * T_vel)[0] <= 0


def _real_loop_jacobian(spec_dict, design, T, kappa_s0):
    """Central-difference Jacobian of the real lagged loop in (s1, y1, psi_F, nu, n)."""
    d = {**spec_dict, "vessel": {**spec_dict["vessel"], "thruster_time_constant": float(T)}}
    spec = spec_from_mapping(d)
    loop = build_loop(spec, design)
    path = loop.path
    s0 = kappa_s0
    pc, psic = np.asarray(path.point(s0), float), float(path.heading(s0))
    kin = loop.controller.kin
    kappa = float(path.curvature(s0))
    c, sn = np.cos(psic), np.sin(psic)
    nu0 = np.array([kin.u_d, kin.v_d, kappa * np.hypot(kin.u_d, kin.v_d)])

    def state(xi):
        X = np.zeros(loop.n_states)
        X[0:2] = pc + np.array([c * xi[0] - sn * xi[1], sn * xi[0] + c * xi[1]])
        X[2] = psic + xi[2]
        X[3:6] = xi[3:6]
        X[6] = s0
        X[7:7 + 6] = xi[6:]
        return X

    def f(xi):
        X = state(xi)
        sig = loop.evaluate(0.0, X)
        dX = loop.rhs(0.0, X)
        r = np.array([float(np.squeeze(v)) for v in loop.error_rates(sig)])
        return np.concatenate([r, dX[3:6], dX[7:13]])

    # equilibrium shaft speeds: those of the law's force at the path
    X0 = state(np.concatenate([[0, 0, 0], nu0, np.zeros(6)]))
    f_cmd = loop.evaluate(0.0, X0)["f_cmd"]
    n0 = ves_shaft = loop.vessel.thrusters.shaft_speed(np.squeeze(f_cmd))
    xi0 = np.concatenate([[0, 0, 0], nu0, ves_shaft])
    assert np.abs(f(xi0)).max() < 1e-8 * max(1.0, np.abs(n0).max())
    h = np.concatenate([[1e-2, 1e-2, 1e-5, 1e-4, 1e-4, 1e-6], 1e-4 * np.abs(n0)])
    J = np.column_stack([(f(xi0 + hk * e) - f(xi0 - hk * e)) / (2 * hk)
                         for hk, e in zip(h, np.eye(12))])
    return J, n0


def test_whole_loop_from_the_real_shaft_speed_loop(circle, tmax, circle_spec_dict):
    """The real loop (shaft speeds, K|n|n, allocation) linearized at the path has the
    spectral abscissa of lag.local_matrix (the force lag), and it crosses zero at T_loc."""
    _, design, ves, kin, kappas = circle
    lins = sampled.local_models(design, ves, kin, kappas)
    T_loc = tmax["local"]
    for T in (0.5, 1.0, 5.0, 0.98 * T_loc, 1.02 * T_loc):
        J, n0 = _real_loop_jacobian(circle_spec_dict, design, T, 10.0)
        a_real = float(np.linalg.eigvals(J).real.max())
        a_model = lag.local_abscissa(lins, T)
        assert a_real == pytest.approx(a_model, rel=2e-3, abs=2e-5)
        assert (a_real < 0) == (T < T_loc)
    assert np.abs(n0).min() > 0  # no thruster idles on the circle
    # and the crossing is T_loc, scanned on a dense T grid of the real loop's model
    Ts = np.linspace(0.5 * T_loc, 1.5 * T_loc, 101)
    ab = np.array([lag.local_abscissa(lins, T) for T in Ts])
    assert np.all(ab[Ts <= T_loc] < 0) and np.all(ab[Ts > 1.001 * T_loc] > 0)


def test_linearization_does_not_depend_on_the_operating_shaft_speed():
    """df/dt = 2K|n| (n_cmd - n)/T against (f_cmd - f)/T to first order, for n0 of both
    signs and several sizes: the factor 2 K |n0| cancels (docs/theory.md sec. 6.9)."""
    K, T = 3.2, 1.0
    for n0 in (-200.0, -3.0, 0.5, 40.0, 250.0):
        for dn_cmd, dn in ((1e-6 * abs(n0), 0.0), (0.0, 1e-6 * abs(n0))):
            n_cmd, n = n0 + dn_cmd, n0 + dn
            fdot = 2 * K * abs(n) * (n_cmd - n) / T
            f_cmd, f = K * abs(n_cmd) * n_cmd, K * abs(n) * n
            assert fdot == pytest.approx((f_cmd - f) / T, rel=1e-5)


def test_lag_mutation_is_caught(circle, tmax):
    """A design whose gains are scaled (a corrupted W) must not pass the recorded T_lag_max:
    the recheck at a time constant just below T_lag_max fails for the mutated design."""
    from dataclasses import replace

    _, design, ves, kin, kappas = circle
    T = 0.99 * tmax["T_lag_max"]
    ok = lag.recheck(design, ves, T, kin, kappas)
    assert ok["abscissa_local"] < 0
    bad = replace(design, W=design.W * 0.2, K=design.K * 0.2)
    worse = lag.recheck(bad, ves, T, kin, kappas)
    assert worse["abscissa_local"] > 0 or worse["margin_velocity"] <= 0


def test_one_second_lag_is_certified_and_a_long_one_refused(tmp_path, tmax):
    assert tmax["T_lag_max"] >= 1.0

    def one(d):
        d["vessel"]["thruster_time_constant"] = 1.0
    checks, report, _ = _run(tmp_path, "paper_circle", one)
    chk = checks["thruster lag certificate"]
    assert chk.status == "pass" and "certified locally" in chk.summary
    assert chk.detail["T_lag_max"] == pytest.approx(tmax["T_lag_max"], rel=2e-3)
    assert "thruster lag (not certified)" not in checks
    assert checks["V1 along trajectory"].status == "bounded"  # away from the path
    assert report["overall"] == "bounded"

    def long(d):
        d["vessel"]["thruster_time_constant"] = round(1.2 * tmax["T_lag_max"], 3)
        d["simulation"]["t_final"] = 20.0
    checks, report, _ = _run(tmp_path, "paper_circle", long)
    chk = checks["thruster lag certificate"]
    assert chk.status == "fail" and "> T_lag_max" in chk.where
    assert report["overall"] == "fail"


def test_idle_thrusters_on_a_straight_path_are_named(tmp_path):
    def one(d):
        d["vessel"]["thruster_time_constant"] = 1.0
        d["simulation"]["t_final"] = 60.0
    checks, _, _ = _run(tmp_path, "straight_line", one)
    chk = checks["thruster lag (not certified)"]
    assert chk.status == "bounded" and "idles on the path" in chk.summary


def test_truth_plant_or_current_is_not_covered_by_the_lag_certificate(tmp_path):
    """The linearization is of the design model at the path: with the truth plant or a
    current (the path point is then not an equilibrium) a lagged run is named not covered
    (it used to pass: the check looked at the controller only)."""
    def truth_current(d):
        d["vessel"]["thruster_time_constant"] = 1.0
        d["simulation"]["t_final"] = 40.0
        d["simulation"]["plant"] = {"model": "truth", "M_scale": [1.15, 0.85, 1.1],
                                    "D_scale": [0.85, 1.2, 0.9],
                                    "current": {"speed": 0.2, "direction_deg": 30.0}}
    checks, _, _ = _run(tmp_path, "paper_circle", truth_current)
    assert "thruster lag certificate" not in checks
    chk = checks["thruster lag (not certified)"]
    assert chk.status == "bounded" and "truth plant" in chk.summary


def test_root_finding_of_T_vel_agrees_with_the_scan_of_feasibility_solves(circle, tmax):
    """``T_vel`` by root finding on the LMI margin (``velocity_t_max``: 5 solves on
    paper_circle) against the scan of feasibility solves it replaced (``first_failure`` on
    ``velocity_certificate``, 34 solves): both are within ``RTOL`` of the same boundary."""
    _, design, ves, _, _ = circle
    mo = lag.vertex_models(design, ves)
    ref = scan.first_failure(lambda T: lag.velocity_certificate(mo, T)[0], lag.T_LO,
                             lag.T_HI, lag.RTOL)
    assert abs(tmax["velocity"] - ref) <= 2 * lag.RTOL * ref
    assert tmax["velocity"] < lag.unstable_velocity(design, ves)


def test_common_lyapunov_margin_changes_sign_at_the_closed_form_boundary():
    """One normal matrix ``A0 + t I``: a common ``X`` with decay ``d`` exists iff the
    spectral abscissa ``-0.5 + t < -d``, so the margin's root is ``t = 0.5 - d`` (closed
    form). A non-normal one whose every Lyapunov matrix has condition number above the
    cap (``[[a, 2], [0, a]]``, ``a = -0.02``: ``X`` needs ``cond >~ (2/0.02)^2``) reads
    as failing: the cap makes the margin conservative, never optimistic."""
    from pfctl.design.lmi import common_lyapunov_margin

    _, s, _, _ = common_lyapunov_margin([np.array([[-0.02, 2.0], [0.0, -0.02]])], 0.0)
    assert s is not None and s < 0
    _, s, _, _ = common_lyapunov_margin([np.array([[-0.02, 2.0], [0.0, -0.02]])], 0.0,
                                        cond_max=1e6)
    assert s is not None and s > 0
    A0 = np.array([[-0.5, 1.0], [-1.0, -0.5]])
    d = 0.1
    for t, sign in ((0.5 - d - 0.02, 1), (0.5 - d + 0.02, -1)):
        _, s, X, _ = common_lyapunov_margin([A0 + t * np.eye(2)], d)
        assert s is not None and np.sign(s) == sign
        if sign > 0:  # the X of a positive margin is a certificate with the decay
            M = (A0 + t * np.eye(2)).T @ X + X @ (A0 + t * np.eye(2)) + 2 * d * X
            assert np.linalg.eigvalsh(M).max() < 0 and np.linalg.eigvalsh(X).min() > 0


def test_a_nan_X_of_the_margin_solve_falls_back_to_the_confirmation_solve(circle,
                                                                            monkeypatch):
    """``velocity_margin`` of an ``X`` with a nan is ``-inf`` (not eigh's LinAlgError), so
    ``velocity_t_max`` confirms ``T_vel`` by ``velocity_certificate`` instead and lands on
    the same period."""
    from pfctl.design import lmi_direct

    _, design, ves, _, _ = circle
    mo = lag.vertex_models(design, ves)
    T_up = lag.unstable_velocity(design, ves)
    T_vel = lag.velocity_t_max(mo, T_up)
    n = mo.mid[0].shape[-1] + mo.mid[1].shape[-1]
    assert lag.velocity_margin(mo, T_vel, np.full((n, n), np.nan)) == -np.inf
    orig, calls = lmi_direct.common_lyapunov_margin, []

    def nan_X(A_list, decay, cond_max=1e3):
        st, s, X, secs = orig(A_list, decay, cond_max)
        return st, s, (None if X is None else np.full(X.shape, np.nan)), secs

    def certificate(mo, T, solver=True, _vc=lag.velocity_certificate):
        calls.append(T)
        return _vc(mo, T, solver)

    monkeypatch.setattr(lmi_direct, "common_lyapunov_margin", nan_X)
    monkeypatch.setattr(lag, "velocity_certificate", certificate)
    assert lag.velocity_t_max(mo, T_up) == T_vel
    assert calls == [T_vel]
