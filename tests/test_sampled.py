"""The sampled-data certificate (pfctl/design/sampled.py, docs/theory.md sec. 10).

Independent checks: the discretized loops are rebuilt here from scipy's ``expm`` and
``quad_vec`` with the delay augmentation written out by hand (Astrom and Wittenmark,
*Computer-Controlled Systems*, sec. 2.3), the gains interpolated from the recorded vertex
``K`` (not through ``interpolate_W``), and the hybrid run integrates the plant exactly
between samples with the held force (a prototype of the simulate change, kept here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate as si
import scipy.linalg as sla

from pfctl.design import sampled
from pfctl.ode import dopri5
from pfctl.simulate import build_loop, simulate
from pfctl.trajectory import record

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


@pytest.fixture(scope="module")
def tmax(circle):
    _, design, ves, kin, kappas = circle
    return {0: sampled.t_max(design, ves, 0.0, kin=kin, kappas=kappas),
            1: sampled.t_max(design, ves, delay_samples=1.0, kin=kin, kappas=kappas)}


# ---------------------------------------------------------------- independent discretization
def _K_of_p(design, p):
    """``K(p)`` as the line through the recorded corner gains (``W`` affine, ``K = W P``)."""
    v = design.vertices[:, 0]
    K_lo, K_hi = design.K[np.argmin(v)], design.K[np.argmax(v)]
    lam = (np.clip(p, v.min(), v.max()) - v.min()) / (v.max() - v.min())
    return (1 - lam) * K_lo + lam * K_hi


def _gamma(A, B, t):
    """``int_0^t e^{A s} ds B = A^-1 (e^{A t} - I) B`` (A is invertible: stable open loop)."""
    return np.linalg.solve(A, (sla.expm(A * t) - np.eye(A.shape[0])) @ B)


def test_gamma_closed_form_matches_quadrature(circle):
    _, _, ves, _, _ = circle
    for p, t in ((0.5, 0.1), (2.8, 3.0)):
        A = ves.A(p)
        quad = si.quad_vec(lambda s, A=A: sla.expm(A * s) @ ves.B, 0.0, t, epsabs=0,
                           epsrel=1e-12)[0]
        assert np.allclose(_gamma(A, ves.B, t), quad, rtol=1e-9, atol=0)


def _closed_loop_reference(A, B, K, T, delay):
    """Ad, Bd by hand. ``delay = m T + f``: over one period the plant sees ``u_{k-m-1}``
    for ``f`` seconds, then ``u_{k-m}``; state ``(z_k, u_{k-1}, .., u_{k-n})``."""
    m = int(math.floor(delay / T + 1e-9))
    f = delay - m * T
    f = 0.0 if f < 1e-9 * T else f
    Ad = sla.expm(A * T)
    G0 = _gamma(A, B, T - f)                        # acts on u_{k-m}
    G1 = sla.expm(A * (T - f)) @ _gamma(A, B, f)    # acts on u_{k-m-1}
    n = m + (1 if f > 0 else 0)
    if n == 0:
        return Ad + G0 @ K
    r = B.shape[1]
    big = np.zeros((3 + r * n, 3 + r * n))
    big[:3, :3] = Ad
    blocks = {m: G0, m + 1: G1}
    for j, G in blocks.items():
        if j == 0:
            big[:3, :3] += G @ K
        elif j <= n:
            big[:3, 3 + r * (j - 1):3 + r * j] += G
    big[3:3 + r, :3] = K
    for j in range(1, n):
        big[3 + r * j:3 + r * (j + 1), 3 + r * (j - 1):3 + r * j] = np.eye(r)
    return big


def _radius(design, ves, T, delay, p_grid):
    return max(float(np.abs(np.linalg.eigvals(_closed_loop_reference(
        ves.A(p), ves.B, _K_of_p(design, p), T, delay))).max()) for p in p_grid)


@pytest.mark.parametrize("T, delay", [(0.1, 0.0), (0.1, 0.1), (0.5, 0.2), (0.4, 0.9),
                                      (2.0, 2.0), (1.0, 0.0)])
def test_loop_matrix_matches_hand_discretization(circle, T, delay):
    _, design, ves, _, _ = circle
    for p in (0.5, 1.3, 2.8):
        ref = _closed_loop_reference(ves.A(p), ves.B, _K_of_p(design, p), T, delay)
        got = sampled.loop_matrix(ves.A(p), ves.B, _K_of_p(design, p), T, delay)
        assert got.shape == ref.shape
        scale = np.abs(ref).max(axis=0, keepdims=True)  # columns differ by 1e14
        assert np.all(np.abs(got - ref) <= 1e-8 * scale)


@pytest.mark.slow
def test_spectral_radius_below_one_up_to_tmax(circle, tmax):
    """Ad(p, T) with the recorded gains: radius < 1 on a dense p grid, every T <= T_max."""
    _, design, ves, _, _ = circle
    p_grid = np.linspace(*design.p_range, 201)
    for key, delay_of in ((0, lambda T: 0.0), (1, lambda T: T)):
        T_cert = tmax[key]["velocity"]
        for T in np.concatenate([[0.1], np.linspace(0.1, 1.0, 7) * T_cert]):
            assert _radius(design, ves, T, delay_of(T), p_grid) < 1.0, (key, T)


@pytest.mark.slow
def test_tmax_meets_the_issue_and_is_tight(circle, tmax):
    _, design, ves, kin, kappas = circle
    assert tmax[0]["T_max"] >= 0.1 and tmax[1]["T_max"] >= 0.1
    for key, d in ((0, 0.0), (1, 1.0)):
        for part, margin in (
                ("velocity", lambda T, d=d: sampled.recheck_T(design, ves, T, d * T)),
                ("T_max", lambda T, d=d: sampled.recheck_T(design, ves, T, d * T, kin,
                                                           kappas))):
            T = tmax[key][part]
            assert margin(T) > 0, (key, part)
            assert margin(1.01 * T) <= 0, (key, part)
    assert sampled.recheck_T(design, ves, 0.1, 0.0, kin, kappas) > 0
    assert sampled.recheck_T(design, ves, 0.1, 0.1, kin, kappas) > 0


@pytest.mark.slow
def test_conservatism_against_true_loss_of_stability(circle, tmax, capsys):
    """T_unstable: smallest T where the linear velocity loop has radius >= 1 at some p."""
    _, design, ves, _, _ = circle
    p_grid = np.linspace(*design.p_range, 201)
    for key, d in ((0, 0.0), (1, 1.0)):
        T_cert = tmax[key]["velocity"]
        lo, hi = T_cert, T_cert
        while _radius(design, ves, hi, d * hi, p_grid) < 1:
            lo, hi = hi, 1.1 * hi
        while hi - lo > 1e-3 * lo:
            mid = 0.5 * (lo + hi)
            if _radius(design, ves, mid, d * mid, p_grid) < 1:
                lo = mid
            else:
                hi = mid
        ratio = hi / T_cert
        with capsys.disabled():
            print(f"\n[delay {key} sample] velocity loop: T_max = {T_cert:.4g} s, "
                  f"T_unstable = {hi:.4g} s, ratio {ratio:.3f}; whole loop locally "
                  f"T_max = {tmax[key]['local']:.4g} s")
        assert 1.0 <= ratio < 2.0


def test_mutations_are_caught(circle):
    _, design, ves, kin, kappas = circle
    p_grid = np.linspace(*design.p_range, 51)
    # A wrong sign in the delay augmentation (the held input enters with -Gamma) is unstable
    # at 10 Hz: the hand-built reference's radius catches it.
    T = 0.1
    bad = []
    for p in p_grid:
        Psi = sampled.loop_matrix(ves.A(p), ves.B, _K_of_p(design, p), T, T)
        Psi[:3, 3:6] *= -1
        bad.append(np.abs(np.linalg.eigvals(Psi)).max())
    assert max(bad) > 1.0
    assert _radius(design, ves, T, T, p_grid) < 1.0
    # A design with flipped gains is refused by the recheck (velocity loop and local).
    from dataclasses import replace

    flipped = replace(design, W=-design.W, K=-design.K)
    assert sampled.recheck_T(flipped, ves, 0.1, 0.0) < 0
    assert sampled.local_radius(flipped, ves, kin, kappas, 0.1) > 1.0
    # A delay split that drops the fractional part (0.15 s read as 0.1 s) changes Psi.
    A, K = ves.A(1.0), _K_of_p(design, 1.0)
    assert np.abs(sampled.loop_matrix(A, ves.B, K, 0.1, 0.15)[:3, :3]
                  - sampled.loop_matrix(A, ves.B, K, 0.1, 0.1)[:3, :3]).max() > 0


# ---------------------------------------------------------------- whole loop, locally
def test_local_equilibrium_and_linearization(circle):
    """The path is an equilibrium of the held law; Psi predicts a small perturbation."""
    spec, design, ves, kin, kappas = circle
    kappa = float(kappas[0])
    x0 = np.array([0.0, 0.0, 0.0, kin.u_d, 0.0, kappa * kin.u_d])
    w0 = sampled._sampled_law(design, ves, kin, x0, kappa)
    assert np.abs(sampled._flow(ves, kappa, x0, w0)[:3]).max() < 1e-12
    assert np.abs(sampled._flow(ves, kappa, x0, w0)[3:]).max() < 1e-12
    # one period of the sampled nonlinear map, integrated here, against Psi
    T = 2.0
    Psi = sampled.local_loop(design, ves, kin, kappa, T, 0.0)
    dx = np.array([0.05, -0.08, 1e-4, 1e-3, -1e-3, 1e-6])
    x = x0 + dx
    w = sampled._sampled_law(design, ves, kin, x, kappa)
    sol = si.solve_ivp(lambda t, y: sampled._flow(ves, kappa, y, w), (0, T), x,
                       rtol=1e-11, atol=1e-13)
    got = sol.y[:, -1] - x0
    pred = Psi @ dx
    assert np.abs(got - pred).max() < 1e-2 * np.abs(pred).max()


# ---------------------------------------------------------------- hybrid prototype
def hybrid_run(spec, design, T, delay=0.0, t_final=None):
    """Sample, hold (ZOH) after ``delay``, integrate the plant exactly between samples.

    The runtime propagates the target as ``s_{k+1} = s_k + T s_dot_k``. Before the first
    update arrives the actuator holds ``tau_0``. Returns samples at ``t_k``.
    """
    loop = build_loop(spec, design)
    ctrl, path, ves = loop.controller, loop.path, loop.vessel
    i0 = spec.simulation.initial
    X0 = loop.initial_state(np.array([i0.x, i0.y, i0.psi]), np.array([i0.u, i0.v, i0.r]))
    x, s = X0[:6].copy(), float(X0[6])
    n = int(round((t_final or spec.simulation.t_final) / T))
    m = int(math.floor(delay / T + 1e-9))
    frac = delay - m * T
    frac = 0.0 if frac < 1e-9 * T else frac

    def plant(tau):
        def f(t, X):
            c, sn = math.cos(X[2]), math.sin(X[2])
            nu = X[3:6]
            return np.concatenate([[c * nu[0] - sn * nu[1], sn * nu[0] + c * nu[1], nu[2]],
                                   ves.Minv @ (tau - ves.D(nu[0]) @ nu)])
        return f

    taus, out = [], dict(y1=[], V1=[], tau_ratio=[], tau_held=[])
    for k in range(n + 1):
        sig = {k: (v[0] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in
               ctrl.command(x[None, :3], x[None, 3:6], np.array([s]), path).items()}
        tau_k = loop.actuate(sig["tau_cmd"][None], np.zeros((1, loop.n_states)))[2][0]
        out["y1"].append(float(sig["y1"]))
        out["V1"].append(float(ctrl.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"])))
        out["tau_ratio"].append(float(np.max(np.abs(tau_k) / ves.tau_max)))
        taus.append(np.asarray(tau_k, float))
        if k == n:
            break
        held = [(frac, taus[max(k - m - 1, 0)])] if frac > 0 else []
        held.append((T - frac, taus[max(k - m, 0)]))
        t = k * T
        for dt, tau in held:
            x = dopri5(plant(tau), (t, t + dt), x, [t + dt], rtol=1e-9, atol=1e-9).y[-1]
            t += dt
        out["tau_held"].append(held[-1][1])
        s = float(path.wrap(s + T * sig["s_dot"]))
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_hybrid_circle_at_10_hz_converges(circle, delay):
    spec, design, _, _, _ = circle
    r = hybrid_run(spec, design, 0.1, delay)
    assert abs(r["y1"][-1]) < 0.01
    assert r["tau_ratio"].max() < 1.0
    dV = np.diff(r["V1"])
    rises = np.flatnonzero(dV > 1e-9 * r["V1"][0])
    # The force held over a period in which y1 changes sign was computed before it: phi_dot
    # jumps there (delta'' jumps at y1 = 0, docs/theory.md sec. 4.1), with or without a
    # delay. Only such periods may raise V1, and only by a small fraction (the rule of
    # verify's sampled-data check); every other sample instant decreases V1.
    y1 = r["y1"]
    crossing = np.sign(y1[:-1]) != np.sign(y1[1:])
    near = np.convolve(crossing, np.ones(3), mode="same") > 0
    assert np.all(near[rises]) and rises.size <= np.count_nonzero(crossing)
    assert np.all(dV[rises] < 1e-2 * r["V1"][rises])


@pytest.mark.slow
def test_hybrid_loses_stability_where_the_local_certificate_ends(circle, tmax):
    """The whole-loop T_max is the real boundary: 0.9 T_max converges, 1.1 T_max does not."""
    spec, design, _, _, _ = circle
    T = tmax[0]["T_max"]
    assert tmax[0]["local"] < tmax[0]["velocity"]  # the kinematic stage binds
    inside = hybrid_run(spec, design, 0.9 * T)
    outside = hybrid_run(spec, design, 1.1 * T)
    assert inside["V1"][-1] < 1e-2 and abs(inside["y1"][-1]) < 0.01
    assert outside["V1"][-1] > 1e2


# ---------------------------------------------------------------- fast certificate pieces
def test_hold_factory_matches_van_loan_on_stacks(circle):
    """The eigendecomposition holds equal scipy's expm of the Van Loan block matrix."""
    _, design, ves, _, _ = circle
    p = np.linspace(*design.p_range, 7)
    A = np.stack([ves.A(pi) for pi in p])
    hold = sampled.hold_factory(A, ves.B)
    for tau in (1e-3, 0.1, 2.5, 12.0):
        Phi, Gam = hold(tau)
        for i, pi in enumerate(p):
            G = np.zeros((6, 6))
            G[:3, :3], G[:3, 3:] = ves.A(pi), ves.B
            E = sla.expm(G * tau)
            assert np.allclose(Phi[i], E[:3, :3], rtol=1e-10, atol=1e-13)
            assert np.allclose(Gam[i], E[:3, 3:], rtol=1e-9, atol=1e-12 * np.abs(E[:3, 3:]).max())


@pytest.mark.parametrize("T, delay", [(0.7, 0.0), (0.7, 0.3), (2.0, 2.5)])
def test_second_input_of_the_local_loop_matches_van_loan(circle, T, delay):
    """``loop_matrix``'s second input (the target speed, held without delay) takes its
    ``Gamma`` over ``T`` from the same eigendecomposition as the first: the difference it
    makes equals scipy's Van Loan ``expm`` (``hold_blocks``) times ``K0``, with and without
    a fractional delay; the rest of the map is the one without it."""
    _, design, ves, kin, kappas = circle
    Ac, Bu, Cu, Bs, Cs = sampled.local_models(design, ves, kin, kappas)[0]
    with_b0 = sampled.loop_matrix(Ac, Bu, Cu, T, delay, B0=Bs, K0=Cs)
    without = sampled.loop_matrix(Ac, Bu, Cu, T, delay)
    ref = sampled.hold_blocks(Ac, Bs, T)[1] @ Cs
    n = Ac.shape[0]
    diff = with_b0 - without
    # the eigendecomposition (condition 6.6e4 here) agrees to cond * eps, as in sec. 10.5
    assert np.allclose(diff[:n, :n], ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())
    assert np.allclose(diff[:, n:], 0.0, atol=1e-10 * np.abs(with_b0).max())
    assert np.allclose(diff[n:], 0.0, atol=0)


def test_norm2_matches_svd():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(50, 6, 4)) * 10.0 ** rng.uniform(-3, 3, (50, 1, 1))
    assert np.allclose(sampled.norm2(M), np.linalg.norm(M, 2, axis=(1, 2)), rtol=1e-12)


@pytest.mark.parametrize("root", [0.0137, 3.7, 250.0])
def test_first_failure_brackets_a_known_root(root):
    calls = []

    def margin(T):
        calls.append(T)
        return 1.0 - T / root if T < 2 * root else -np.inf  # -inf: centre not Schur

    got = sampled.first_failure(margin, T_lo=1e-3, rtol=1e-3)
    assert margin(got) > 0 and got > root * (1 - 1e-3)
    assert len(calls) < 40  # scan by 2 and secant steps, not a 1.25 scan + bisection


def test_check_reuses_models_and_recheck_agrees(circle):
    _, design, ves, kin, kappas = circle
    mo = sampled.models(design, ves)
    for T, d in ((0.1, 0.0), (0.1, 0.1), (2.0, 0.35)):
        a = sampled.check(design, ves, T, d, prepared=mo).margin
        b = sampled.check(design, ves, T, d).margin
        assert a == b
    lin = sampled.local_models(design, ves, kin, kappas)
    assert (sampled.local_radius(design, ves, kin, kappas, 0.5, 0.1, prepared=lin)
            == sampled.local_radius(design, ves, kin, kappas, 0.5, 0.1))


def test_design_records_tmax(circle):
    """design.h5 holds the T_max that t_max computes now (no delay, one sample)."""
    _, design, ves, kin, kappas = circle
    a = design.attrs
    assert a["sampled_T_max"] == a["sampled_T_max_no_delay"] >= 0.1
    r = sampled.t_max(design, ves, delay_samples=1.0, kin=kin, kappas=kappas)
    assert a["sampled_T_max_one_sample"] == pytest.approx(r["T_max"], rel=1e-12)
    assert a["sampled_margin_10hz_no_delay"] > 0 and a["sampled_margin_10hz_one_sample"] > 0


# ---------------------------------------------------------------- the hybrid simulation
def _sampled_spec(make_spec, d, T, delay=0.0, t_final=None, **sim):
    d = dict(d)
    d["simulation"] = dict(d["simulation"], sample_time=T, delay=delay, **sim)
    if t_final is not None:
        d["simulation"]["t_final"] = t_final
    return make_spec(d)


def test_spec_keys_are_checked(make_spec, circle_spec_dict):
    from pfctl.errors import SpecError

    for sim, word in ((dict(delay=0.1), "sample_time"), (dict(sample_time=0.1, delay=1.5),
                                                          "at most 10"),
                      (dict(sample_time=-0.1), "sample_time"),
                      (dict(sample_time=0.1, method="LSODA"), "DOPRI5")):
        d = dict(circle_spec_dict)
        d["simulation"] = dict(d["simulation"], **sim)
        with pytest.raises(SpecError, match=word):
            make_spec(d)
    s = _sampled_spec(make_spec, circle_spec_dict, 0.1, 0.1)
    assert s.simulation.sample_time == 0.1 and s.simulation.delay == 0.1


def test_held_rhs_at_the_sample_is_the_continuous_rhs(circle, make_spec, circle_spec_dict):
    """At the instant of sampling the held command is the law's: held_rhs = rhs."""
    spec, design, _, _, _ = circle
    loop = build_loop(spec, design)
    rng = np.random.default_rng(0)
    for _ in range(5):
        X = loop.initial_state(np.array([rng.uniform(-500, 500), rng.uniform(-500, 500),
                                         rng.uniform(-3, 3)]),
                               np.array([rng.uniform(0.5, 2.5), rng.uniform(-0.2, 0.2),
                                         rng.uniform(-0.01, 0.01)]))
        X[6] += rng.uniform(-20, 20)
        cmd = loop.sample(X)
        assert np.allclose(loop.held_rhs(cmd.tau_cmd, cmd.s_dot)(0.0, X), loop.rhs(X),
                           rtol=1e-13, atol=1e-15)
        # and the command is frozen: moving the state does not change the force
        X2 = X.copy()
        X2[:3] += [5.0, -3.0, 0.1]
        f = loop.held_rhs(cmd.tau_cmd, cmd.s_dot)
        assert np.allclose(f(0.0, X2)[3:7], f(0.0, X)[3:7], rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.15])
def test_simulate_sampled_matches_the_prototype(circle, make_spec, circle_spec_dict, delay):
    """pfctl.simulate (held-command closed loop) against the independent prototype above
    (its own plant right-hand side, FIFO and target update), 60 s at 10 Hz."""
    spec, design, _, _, _ = circle
    s = _sampled_spec(make_spec, circle_spec_dict, 0.1, delay, t_final=60.0,
                      rtol=1e-9, atol=1e-9)
    traj = simulate(s, design)
    ref = hybrid_run(s, design, 0.1, delay)
    assert traj.t_samples.shape == (601,) and traj.tau_held.shape == (601, 3)
    assert np.allclose(traj.t_samples, 0.1 * np.arange(601), atol=1e-12)
    assert np.abs(traj.y1_samples - ref["y1"]).max() < 1e-5
    assert np.allclose(traj.V1_samples, ref["V1"], rtol=1e-5)
    m = int(math.floor(delay / 0.1 + 1e-9))
    k = np.arange(600)
    late = traj.tau_held[np.maximum(k - m, 0)]  # the force acting after t_k + frac
    assert np.abs(late - ref["tau_held"]).max() < 1e-5 * np.abs(late).max()


def test_sim_h5_round_trip_of_sample_signals(circle, make_spec, circle_spec_dict, tmp_path):
    from pfctl.io.hdf5 import read_sim, write_sim

    spec, design, _, _, _ = circle
    s = _sampled_spec(make_spec, circle_spec_dict, 0.5, 0.5, t_final=20.0)
    traj = simulate(s, design)
    write_sim(tmp_path / "sim.h5", traj, "a" * 64, "b" * 64)
    back = read_sim(tmp_path / "sim.h5")
    for k in ("t_samples", "tau_held", "V1_samples", "y1_samples", "xc"):
        assert np.array_equal(back[k], traj[k])
    assert back.t_samples.size == 41 and back["t"].size == 41
    assert back.attrs["sample_time"] == 0.5 and back.attrs["delay"] == 0.5


@pytest.mark.slow
def test_sampled_at_100_hz_matches_continuous(circle, make_spec, circle_spec_dict):
    """The issue's check: T = 0.01 s, RMS |y1| within 1 % of the continuous run (60 s)."""
    spec, design, _, _, _ = circle
    d = dict(circle_spec_dict)
    d["simulation"] = dict(d["simulation"], t_final=60.0)
    cont = simulate(make_spec(d), design)
    samp = simulate(_sampled_spec(make_spec, circle_spec_dict, 0.01, t_final=60.0), design)
    y1c, y1s = cont["errors"][:, 1], samp["errors"][:, 1]
    assert y1c.shape == y1s.shape
    rel = np.sqrt(np.mean(y1s**2)) / np.sqrt(np.mean(y1c**2)) - 1
    assert abs(rel) < 0.01
    assert abs(rel) > 0  # a sampled run that is the continuous one would be a bug


def test_runtime_step_propagates_s_as_the_simulator(circle_spec_dict, write_yaml, tmp_path):
    """pfctl_step (the exported runtime) from the simulated state at t_k gives the
    simulated s at t_{k+1}: s_{k+1} = s_k + T s_dot_k in both; its tau is the held one."""
    from pfctl import workflows
    from pfctl.io.hdf5 import read_sim
    from pfctl.runtime import ExportedController

    T = 0.1
    d = dict(circle_spec_dict)
    d["simulation"] = dict(d["simulation"], sample_time=T, t_final=20.0, output_rate=10.0)
    run = tmp_path / "run"
    workflows.run_design(write_yaml(tmp_path, d), run)
    workflows.run_simulation(run, plot=False)
    # uncertified allowed: 20 s does not reach the path ("performance" fails; the
    # sampled checks pass: test_verify_recomputes_the_held_command_and_catches_edits)
    workflows.run_export(run, "json", run / "json", allow_uncertified=True)
    rt = ExportedController.load(run / "json" / "pfctl_controller.json")
    traj = read_sim(run / "sim.h5")
    assert np.allclose(traj["t"], traj.t_samples, atol=1e-12)  # outputs at the samples
    eta, nu, xc = traj["eta"], traj["nu"], traj["xc"]
    nxt, tau, code = rt.step(T, eta[:-1], nu[:-1], xc[:-1])
    assert np.abs(nxt[:, 0] - xc[1:, 0]).max() < 1e-9
    assert np.ptp(xc[:, 0]) > 1e-2  # the target moved (slowly: it waits for the vessel)
    # tau before allocation equals the held command; allocated, the recorded held force
    assert np.allclose(tau, traj["tau_cmd"][:-1], rtol=1e-9, atol=1e-6)


def _verified(spec, design, sim, attrs):
    from pfctl.verify import verify_run

    return {c.name: c for c in verify_run(spec, design, sim, attrs)}


@pytest.mark.parametrize("delay", [0.0, 0.15])
def test_verify_recomputes_the_held_command_and_catches_edits(circle, make_spec,
                                                              circle_spec_dict, tmp_path,
                                                              delay):
    """verify of a sampled run (10 Hz, output 2 Hz: four hold pieces inside every output
    interval; 0.15 s of delay: a FIFO of one sample and a mid-period update) recomputes
    every signal with the held command it replays from the recorded states, and the
    replay is the solution check: the run passes both; a position moved by 1 m fails the
    solution there; an edited held force, and the continuous law's signals in place of
    the sampled ones, fail "recorded signals"."""
    from pfctl.io.hdf5 import read_sim, write_sim
    from pfctl.verify.recompute import state_rows

    spec, design, _, _, _ = circle
    s = _sampled_spec(make_spec, circle_spec_dict, 0.1, delay, t_final=60.0)
    write_sim(tmp_path / "sim.h5", simulate(s, design), "a" * 64, "b" * 64)
    traj = read_sim(tmp_path / "sim.h5")
    sim, attrs = dict(traj.data), traj.attrs
    ok = _verified(s, design, sim, attrs)
    assert ok["recorded signals"].status == "pass", ok["recorded signals"].summary
    assert ok["closed-loop solution"].status == "pass", ok["closed-loop solution"].summary
    assert "replayed" in ok["closed-loop solution"].summary

    loop = build_loop(s, design)
    X, _ = state_rows(loop, sim)
    loop = loop.started(X[0])
    k = len(X) // 3
    X = X.copy()
    X[k, 0] += 1.0
    moved = dict(sim, **record(loop, [(sim["t"], X)])[0])  # consistent continuous signals
    bad = _verified(s, design, moved, attrs)
    assert bad["recorded signals"].status == "fail"  # the continuous law's signals
    sol = bad["closed-loop solution"]
    assert sol.status == "fail"
    t0 = float(sol.where.split("=")[1].split("..")[0])
    assert abs(t0 - sim["t"][k]) <= 0.5 + 1e-9  # the interval that ends at the edit

    held = dict(sim, tau_held=sim["tau_held"] * np.array([1.0, 1.0, 1.001]))
    assert _verified(s, design, held, attrs)["recorded signals"].where.startswith("tau_held")


# ---------------------------------------------------------------- the judged runs (CLI)
def _verify_json(run):
    import json

    return json.loads((run / "verify.json").read_text())


def _sampling(report):
    return next(c for c in report["checks"] if c["name"] == "sampled-data certificate")


@pytest.mark.slow
def test_cli_circle_at_10_hz_passes_and_above_tmax_fails(circle_spec_dict, write_yaml,
                                                         tmp_path, cli):
    """paper_circle with sample_time 0.1: verify exits 0 with T_max >= 0.1 s, the run
    converges within the thruster limits; at 2 T_max and 1.2 T_max verify exits 1 and
    names the sampled-data check."""
    from pfctl.io.hdf5 import read_sim

    d = dict(circle_spec_dict)
    d["simulation"] = dict(d["simulation"], sample_time=0.1)
    run = tmp_path / "t01"
    assert cli("design", write_yaml(tmp_path, d, "t01.yaml"), "--out", run).exit_code == 0
    assert cli("simulate", run, "--no-plot").exit_code == 0
    res = cli("verify", run)
    assert res.exit_code == 0, res.stdout
    rep = _verify_json(run)
    assert rep["overall"] == "pass" and rep["T_max"] >= 0.1 and rep["sample_time"] == 0.1
    assert _sampling(rep)["status"] == "pass"
    traj = read_sim(run / "sim.h5")
    assert abs(traj["errors"][-1, 1]) < 0.01
    assert np.all(np.abs(traj.tau_held) <= np.asarray(traj.attrs["tau_max"]) * (1 + 1e-9))
    T_max = rep["T_max"]
    for factor in (2.0, 1.2):
        d["simulation"] = dict(d["simulation"], sample_time=round(factor * T_max, 6))
        name = f"x{factor:g}"
        r = tmp_path / name
        assert cli("design", write_yaml(tmp_path, d, name + ".yaml"), "--out",
                   r).exit_code == 0
        assert cli("simulate", r, "--no-plot").exit_code == 0
        res = cli("verify", r)
        assert res.exit_code == 1, (factor, res.stdout)
        assert "sampled-data certificate" in res.stdout
        row = next(line for line in res.stdout.splitlines()
                   if line.startswith("sampled-data certificate"))
        assert " fail " in row and "> T_max" in row
        assert _sampling(_verify_json(r))["status"] == "fail"


def test_continuous_run_reports_tmax_as_information(circle_design, copy_run):
    """sample_time = 0: the check passes and reports design.h5's T_max."""
    from pfctl import workflows

    run = copy_run(circle_design)
    checks, rep = workflows.run_verify(run)
    c = _sampling(rep)
    assert c["status"] == "pass" and c["margin"] is None
    assert c["detail"]["T_max"] >= 0.1 and rep["T_max"] == c["detail"]["T_max"]
    assert rep["sample_time"] == 0.0


def test_sample_rises_excuse_only_sign_changes_of_y1():
    from pfctl.verify.sampling import sample_rises

    V1 = np.array([10.0, 9.0, 8.0, 8.01, 7.0, 6.0])
    y1 = np.array([3.0, 2.0, 0.5, -0.1, -0.05, -0.01])
    assert sample_rises(V1, y1)["unexcused"] == 0 and sample_rises(V1, y1)["rises"] == 1
    assert sample_rises(V1, np.abs(y1))["unexcused"] == 1      # no sign change: refused
    V1b = V1.copy()
    V1b[3] = 8.5                                                 # 6 % rise: too large
    assert sample_rises(V1b, y1)["unexcused"] == 1


def test_sampled_derivative_check_uses_whole_pieces_and_catches_a_wrong_rate(
        circle, make_spec, circle_spec_dict):
    """At T = 2 s (longer than a 1 s Simpson stencil) the recorded V1dot of the sampled
    loop integrates to the recorded V1 inside each hold piece; 5 % off is caught."""
    from pfctl.verify.sampling import check_derivative_sampled

    spec, design, _, _, _ = circle
    s = _sampled_spec(make_spec, circle_spec_dict, 2.0, t_final=120.0)
    traj = simulate(s, design)
    sim = dict(traj.data)
    c = check_derivative_sampled(sim, 2e-2, s.simulation)
    assert c.status == "pass" and c.detail["stencils"] > 50
    bad = dict(sim, V1dot=1.05 * sim["V1dot"])
    assert check_derivative_sampled(bad, 2e-2, s.simulation).status == "fail"


@pytest.mark.parametrize("n", [3, 6, 9, 14])
def test_numpy_lyapunov_solves_match_scipy(n):
    """``design.lyap`` (Kronecker form in numpy, scipy above ``KRON_MAX``) against scipy's
    Schur-based solvers, and the residual of each equation."""
    from pfctl.design import lyap

    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    Ad = 0.9 * A / np.abs(np.linalg.eigvals(A)).max()        # Schur stable
    Ac = A - (np.linalg.eigvals(A).real.max() + 0.3) * np.eye(n)  # Hurwitz
    Q = rng.normal(size=(n, n))
    Q = Q @ Q.T
    Xd, Xc = lyap.discrete(Ad, Q), lyap.continuous(Ac, Q)
    assert np.allclose(Xd, sla.solve_discrete_lyapunov(Ad, Q), rtol=1e-9, atol=1e-10)
    assert np.allclose(Xc, sla.solve_continuous_lyapunov(Ac, Q), rtol=1e-9, atol=1e-10)
    assert np.abs(Ad @ Xd @ Ad.T - Xd + Q).max() < 1e-9 * np.abs(Q).max() * np.abs(Xd).max()
    assert np.abs(Ac @ Xc + Xc @ Ac.T - Q).max() < 1e-9 * np.abs(Q).max() * np.abs(Xc).max()


def test_check_without_inputs_in_flight_skips_only_identical_norms(circle):
    """sampled.check's shortcut: without rows of inputs in flight (no delay, no hold
    states) the mixed matrices are the grid's own, so their norms are ``rho`` itself
    (bitwise); with a delay they differ, and there the mixes are still computed."""
    design, ves = circle[1], circle[2]
    mo = sampled.models(design, ves)
    As, Bs, Ks = mo.lines[0]
    for T, delay in ((0.5, 0.0), (0.5, 0.5)):
        Psis = sampled.loop_matrix(As, Bs, Ks, T, delay, hold=mo.holds[0] if mo.holds else None)
        lo_mix = Psis[:-1].copy()
        lo_mix[:, As.shape[1]:] = Psis[1:, As.shape[1]:]
        same = np.array_equal(sampled.norm2(lo_mix), sampled.norm2(Psis[:-1]))
        assert same == (Psis.shape[1] == As.shape[1])
    assert sampled.check(design, ves, 0.5, 0.0, prepared=mo).margin > 0
