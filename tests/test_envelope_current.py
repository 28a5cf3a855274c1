"""The envelope of the current law (pfctl/envelope/current_env.py, current_check.py;
docs/theory.md sec. 6.10.11) on current_circle."""

from __future__ import annotations

import numpy as np
import pytest

from pfctl import current as C
from pfctl import envelope as E
from pfctl.envelope import current_check as CC
from pfctl.envelope import current_env as CE

SEED = 60493  # held out: used nowhere else


@pytest.fixture(scope="module")
def cur(config_design):
    spec, design = config_design("current_circle")
    ves, path, law, al = E.built(spec)
    env = E.envelope_of(design, spec, (ves, path, law, al), use_stored=False)
    m = E._model(design, ves, law, al)
    return dict(spec=spec, design=design, ves=ves, path=path, law=law, al=al, env=env, m=m)


def _random_states(c, rng, n, scale=(10.0, 10.0, 0.1)):
    path = c["path"]
    s = rng.uniform(0, path.length, n)
    s1, y1, e = (rng.uniform(-1, 1, n) * k for k in scale)
    z = rng.uniform(-1, 1, (n, 3)) * [0.05, 0.02, 0.002]
    ang, rv = rng.uniform(0, 2 * np.pi, n), 0.6 * np.sqrt(rng.random(n))
    V_hat = np.stack([rv * np.cos(ang), rv * np.sin(ang)], -1)
    return s, s1, y1, e, z, V_hat


def test_force_split_reproduces_the_current_law(cur):
    """f0 + H(p) z + z_u c + Gf . R^T Vu_dot equals T^+ tau_cmd of current.command at random
    states, estimates beyond the saturation and observer errors: every current-dependent
    term (crab angle, target speed, Vu_dot in phi_dot) is in the split."""
    c, m = cur, cur["m"]
    claw, path = c["env"].claw, c["path"]
    rng = np.random.default_rng(3)
    s, s1, y1, e, z, V_hat = _random_states(c, rng, 400)
    Vu = np.stack([np.asarray(a) for a in claw.sat.apply(V_hat[:, 0], V_hat[:, 1])], -1)
    eta, nu = CE.state_from_errors(claw, path, s, s1, y1, e, z, Vu)
    q_t = rng.uniform(-3, 3, (400, 2))
    sig = C.command(m.ctrl, claw, eta, nu, s, eta[:, :2] - q_t, V_hat, path, grad=False)
    assert np.allclose(sig["e"], e, atol=1e-12) and np.allclose(sig["y1"], y1, atol=1e-9)
    f_ref = sig["tau_cmd"] @ c["al"].T_pinv.T
    cs, cy = claw.frame(sig["psi_c"], Vu[:, 0], Vu[:, 1])
    f0, H, cz, Gf = CE.force_terms(m, claw, s1, y1, e, path.curvature(s)[0], cs, cy)
    lam = (nu[:, 0] - m.ctrl.p_min) / (m.ctrl.p_max - m.ctrl.p_min)
    Hp = (1 - lam)[:, None, None] * H[:, 0] + lam[:, None, None] * H[:, 1]
    Vd = sig["Vu_dot"]
    cd = np.stack(claw.frame(sig["psi_c"], Vd[:, 0], Vd[:, 1]), -1)
    f = f0 + np.einsum("ntj,nj->nt", Hp, z) + z[:, :1] * cz + np.einsum("ntk,nk->nt", Gf, cd)
    assert np.allclose(f, f_ref, rtol=1e-9, atol=1e-9 * np.abs(f_ref).max())
    # the bias observer's subtracted force -S(M b_hat) is exactly the extra force term
    b_hat = rng.uniform(-1, 1, (400, 3)) * np.array([0.3, 0.1, 0.003])
    sig_b = C.command(m.ctrl, claw, eta, nu, s, eta[:, :2] - q_t, V_hat, path, grad=False,
                      nu_hat=nu, b_hat=b_hat)
    if claw.bias is not None and claw.bias.enabled:
        assert np.allclose(sig_b["tau_cmd"] - sig["tau_cmd"], -sig_b["f_u"], rtol=1e-9,
                           atol=1e-9 * np.abs(sig["tau_cmd"]).max())
        assert np.all(np.abs(sig_b["f_u"]) <= claw.bias.f1 * (1 + 1e-12))
    # mutation: without the Vu_dot part the split misses the command
    f_wo = f - np.einsum("ntk,nk->nt", Gf, cd)
    assert not np.allclose(f_wo, f_ref, rtol=1e-9, atol=1e-9 * np.abs(f_ref).max())


def test_level_and_keys(cur):
    env = cur["env"]
    assert isinstance(env, CE.CurrentEnvelope) and env.binding == "thrust" and env.level > 0
    assert np.all(env.thrust_bound < 1 - E.SAT_RTOL)
    assert env.beta == pytest.approx(C.from_spec(cur["spec"].design, cur["m"].ctrl,
                                                 cur["path"]).beta)
    d = env.to_dict()
    for k in ("y1_max", "s1_max", "heading_error_max", "velocity_error_max", "level", "beta",
              "observer_error_max", "estimate_age_half_level", "current_max"):
        assert k in d
    # the current costs thrust: the level is below the law without current's
    assert env.level < E.compute(cur["design"], cur["ves"], cur["path"], cur["law"],
                                 cur["al"], 21).level


def test_extra_force_enters_the_bound_in_one_place(cur):
    """A bounded extra force per body axis adds |T^+| tau_extra to every node bound."""
    from dataclasses import replace

    m, claw = cur["m"], cur["env"].claw
    tx = np.array([2e4, 1e4, 5e5])
    m2 = replace(m, tau_extra=tx)
    x = (np.array([1.0, -3.0]), np.array([2.0, 0.5]), np.array([0.01, -0.02]))
    a1, b1 = CE.thrust_bound_at(m, claw, *x, 1 / 300, 0.1, -0.2, 1e-4)
    a2, b2 = CE.thrust_bound_at(m2, claw, *x, 1 / 300, 0.1, -0.2, 1e-4)
    assert np.allclose(a2 - a1, (np.abs(m.T_pinv) @ tx)[None]) and np.allclose(b1, b2)


def test_node_bound_without_the_H_stack_matches_the_split(cur):
    """``thrust_bound_at`` (``level.bound_terms``, no ``(n, 2, nt, 3)`` stack) against
    ``z_bound`` of ``force_terms``' split plus ``|Gf| vdot_max``, at random nodes and
    estimates: the same numbers to rounding."""
    from pfctl.envelope import level as EL

    m, claw = cur["m"], cur["env"].claw
    rng = np.random.default_rng(4)
    n = 300
    s1, y1, e = rng.uniform(-8, 8, n), rng.uniform(-8, 8, n), rng.uniform(-0.1, 0.1, n)
    cs, cy = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)
    a, b = CE.thrust_bound_at(m, claw, s1, y1, e, 1 / 300, cs, cy, 2e-4)
    f0, H, cz, Gf = CE.force_terms(m, claw, s1, y1, e, 1 / 300, cs, cy)
    a_ref, b_ref = EL.z_bound(m, f0, H, cz)
    a_ref = a_ref + np.linalg.norm(Gf, axis=-1) * 2e-4
    assert np.allclose(a, a_ref, rtol=1e-12, atol=0) and np.allclose(b, b_ref, rtol=1e-12)


def test_recheck_passes_and_fails_for_the_doubled_level(cur):
    c = cur
    args = (c["env"], c["design"], c["ves"], c["path"], c["law"], c["al"])
    r = CC.recheck(*args, samples=6000, seed=21)
    assert r["ok"], r["checks"]
    assert r["thrust_max"] <= c["env"].thrust_bound.max()
    bad = CC.recheck(*args, samples=6000, seed=21, level=4 * c["env"].level)
    assert not bad["checks"]["thrust"]
    # V_T needs its observer weight: with beta * 1e-6 the cross terms win somewhere (the
    # sampled threshold is near 1e-5 beta: beta_min's constants are worst cases)
    from dataclasses import replace

    weak = CC.recheck(replace(c["env"], beta=c["env"].beta * 1e-6), *args[1:], samples=6000,
                      seed=21)
    assert not (weak["checks"]["invariance"] and weak["checks"]["decrease"])


def test_observer_error_max_and_the_zero_estimate(cur):
    """A start on the path (z = 0) with V~(0) = V_c is inside iff |V_c| <= observer_error_max;
    the simulation's own start (V_hat = 0) at current_max is outside."""
    env, path, claw = cur["env"], cur["path"], cur["env"].claw
    eta, nu = CE.state_from_errors(claw, path, 100.0, 0.0, 0.0, 0.0, np.zeros(3), np.zeros(2))
    for k, inside in ((0.99, True), (1.01, False)):
        V_c = k * env.observer_error_max * np.array([0.6, 0.8])
        assert (CE.start_V_T(env, path, eta, nu, V_c) <= env.level) is inside
    assert CE.start_V_T(env, path, eta, nu, [0.0, env.current_max]) > env.level
    # after estimate_age_half_level s the estimate leaves half the level: closed form
    from scipy.linalg import expm

    T = env.estimate_age(0.5)
    x = expm(claw.observer.A * T)[:, 1] * env.current_max
    assert env.beta * (x @ env.Po @ x) <= 0.5 * env.level * (1 + 1e-9)
    x = expm(claw.observer.A * 0.99 * T)[:, 1] * env.current_max
    assert env.beta * (x @ env.Po @ x) > 0.5 * env.level


def _run_converged(spec, design, eta, nu, V_c):
    """A run from ``(eta, nu)`` under the constant current ``V_c`` with the estimate
    converged at the start (``q_hat = q``, ``V_hat = V_c``): the envelope's assumption."""
    from pfctl.ode import dopri5
    from pfctl.simulate import _t_eval, build_loop
    from pfctl.spec import InitialState
    from pfctl.trajectory import record

    sim = spec.simulation
    cur = sim.plant.current.model_copy(update={"speed": float(np.hypot(*V_c)),
                                               "direction": float(np.arctan2(V_c[1], V_c[0]))})
    ini = InitialState(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                       u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    sp = spec.model_copy(update={"simulation": sim.model_copy(update={
        "plant": sim.plant.model_copy(update={"current": cur}), "initial": ini,
        "t_final": 300.0})})
    loop = build_loop(sp, design)
    X0 = loop.initial_state(np.asarray(eta, float), np.asarray(nu, float))
    X0[loop.ix_obs.start + 2:loop.ix_obs.start + 4] = V_c
    loop = loop.started(X0)
    t = _t_eval(sp.simulation)
    sol = dopri5(loop.rhs, (0.0, t[-1]), X0, t, rtol=sp.simulation.rtol,
                 atol=sp.simulation.atol)
    return record(loop, [(sol.t, sol.y)])[0], loop


@pytest.mark.slow
def test_random_starts_and_currents_in_the_box(cur):
    """Starts uniform in the reported box at random targets (held-out seed), random
    constant currents up to current_max, the estimate converged: inside ({V_T <= c} at
    the start), zero saturated samples, thrust within capacity, V_T non-increasing,
    convergence."""
    env, path, claw, spec = cur["env"], cur["path"], cur["env"].claw, cur["spec"]
    box = env.box
    rng = np.random.default_rng(SEED)
    for _ in range(4):
        h = np.r_[box["s1_max"], box["y1_max"], box["heading_error_max"],
                  box["velocity_error_max"]]
        x = rng.uniform(-1, 1, 6) * h
        a, r = rng.uniform(0, 2 * np.pi), env.current_max * np.sqrt(rng.random())
        V_c = r * np.array([np.cos(a), np.sin(a)])
        s = rng.uniform(0, path.length)
        eta, nu = CE.state_from_errors(claw, path, s, *x[:3], x[3:], V_c)
        VT0 = CE.start_V_T(cur["env"], path, eta, nu, V_c, q_hat=eta[:2], V_hat=V_c)
        assert VT0 <= env.level
        data, loop = _run_converged(spec, cur["design"], eta, nu, V_c)
        assert data["t"][-1] == pytest.approx(300.0)
        assert int(np.sum(data["saturated"])) == 0
        assert np.all(np.abs(data["thrust"]) < cur["ves"].thrusters.f_max)
        VT = CC.run_V_T(env, data)
        assert VT[0] == pytest.approx(VT0, rel=1e-9, abs=1e-9 * env.level)
        assert np.all(VT <= env.level * (1 + 1e-9))
        assert np.max(np.diff(VT)) <= 1e-9 * env.level
        assert abs(data["errors"][-1, 1]) < 1e-2 and VT[-1] < 1e-3 * VT[0] + 1e-6


@pytest.mark.slow
def test_verify_reports_the_envelope_of_current_circle(cur):
    """verify's envelope check on the shipped current_circle run: the issue's keys, the
    start (350 m off, estimate at zero) outside, the run inside from some time on with no
    saturated sample and V_T not rising; the recorded V_T equals the envelope's."""
    from pfctl.simulate import simulate
    from pfctl.verify.run import verify_run

    spec, d = cur["spec"], cur["design"]
    tr = simulate(spec, d)
    checks = verify_run(spec, d, tr.data, tr.attrs)
    ch = next(c for c in checks if c.name == "envelope")
    b = ch.detail
    assert str(ch.status) == "pass", ch.summary
    assert b["start_inside"] is False and b["not_covered"] == []
    assert b["y1_max"] > 0 and len(b["velocity_error_max"]) == 3
    assert b["recheck"]["ok"] and b["recheck"]["saturated"] == 0
    run = b["run"]
    assert 0 < run["enters_envelope_at"] < spec.simulation.t_final
    assert run["saturated_samples"] == 0
    assert run["V1_max_rise"] <= spec.verify.rtol * cur["env"].level
    VT = CC.run_V_T(cur["env"], tr.data)
    assert np.allclose(VT, tr["V_T"], rtol=1e-9, atol=1e-9 * cur["env"].level)
    assert b["start_V_T"] == pytest.approx(VT[0], rel=1e-6)


def test_the_crab_law_on_intervals(cur):
    """interval_current encloses the current law's node bound: equal at points (both
    sides of y1 = 0) and above 100 random points of each of 100 small random boxes."""
    from pfctl.envelope import interval_current as IC
    from pfctl.envelope.interval import Iv

    m, claw, k = cur["m"], cur["env"].claw, float(cur["path"].k[0])
    rng = np.random.default_rng(8)
    n = 200
    x = [rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(-0.06, 0.06, n),
         rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n)]
    A0, b = CE.thrust_bound_at(m, claw, x[0], x[1], x[2], k, x[3], x[4], 1e-5)
    for side in (1.0, -1.0):
        sel = np.sign(x[1]) == side
        a2, b2 = IC.cell_bound(m, claw, *(Iv(v[sel]) for v in x), k, side, 1e-5)
        assert np.allclose(a2, A0[sel], rtol=1e-11) and np.allclose(b2, b[sel], rtol=1e-11)
    nb = 100
    lo = np.stack([v[:nb] for v in x], -1)
    lo[:, 1] = np.abs(lo[:, 1])
    h = np.array([0.3, 0.3, 0.003, 0.05, 0.05])
    A0c, bc = IC.cell_bound(m, claw, *(Iv(lo[:, j], lo[:, j] + h[j]) for j in range(5)), k,
                            1.0, 1e-5)
    pts = lo[None] + rng.random((100, nb, 5)) * h
    p = [pts[..., j].ravel() for j in range(5)]
    a_pt, b_pt = CE.thrust_bound_at(m, claw, p[0], p[1], p[2], k, p[3], p[4], 1e-5)
    assert np.all(a_pt.reshape(100, nb, -1) <= A0c[None])
    assert np.all(b_pt.reshape(100, nb, -1) <= bc[None])


@pytest.mark.parametrize("c0, slope_guess", [(20.0, 0.25), (40.0, 0.25), (26.0, 1.5),
                                              (5.0, 0.05)])
def test_predicted_level_finds_the_crossing_of_a_power_law(c0, slope_guess):
    """The fine-grid search (``_predicted_level``) against a closed form: ``bound(c) =
    (c / c_star)^s``, crossing the limit at ``c_star`` exactly. Whatever the first guess
    (below, above) and the slope it is given (right, 6x off), the level is certified
    (``bound < limit``), within the stopping rule of the crossing, and found in a few
    evaluations."""
    c_star, s, limit = 26.4, 0.27, 1.0
    calls = []

    def bound(c):
        calls.append(c)
        return (c / c_star) ** s

    got = CE._predicted_level(bound, c0, slope_guess, 1e4, limit)
    assert bound(got) < limit
    assert got > c_star * np.exp(-max(5e-3, 1e-3 / s)) * (1 - 1e-12)
    assert len(calls) <= 12
    assert CE._predicted_level(bound, c0, slope_guess, 10.0, limit) == 10.0  # hi certified


def test_coarse_slope_is_the_secant_across_the_crossing():
    """``_coarse_slope`` of a memo of ``(c, n) -> [(bound, share)]`` entries: the secant
    between the largest certified and the smallest uncertified coarse level."""
    lim = 1 - E.level.SAT_RTOL
    memo = {(c, 11): [(np.array([(c / 13.0) ** 0.3]), None)] for c in (5.0, 12.0, 14.0, 30.0)}
    memo[(25.0, 21)] = [(np.array([0.5]), None)]  # other grids are ignored
    want = np.log((14 / 13) ** 0.3 / (12 / 13) ** 0.3) / np.log(14 / 12)
    assert CE._coarse_slope(memo, 11) == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx(0.3, rel=1e-12) and lim < 1
    assert CE._coarse_slope({(5.0, 11): [(np.array([0.5]), None)]}, 11) == 0.25
