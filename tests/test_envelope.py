"""The certified operating envelope (pfctl/envelope/, docs/theory.md sec. 6.10) on paper_circle."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pfctl import envelope as E
from pfctl import paths
from pfctl import vessel as V
from pfctl.allocation import Allocator
from pfctl.control import Controller
from pfctl.envelope import level as EL
from pfctl.envelope import search as ES
from pfctl.guidance import KinematicLaw
from pfctl.simulate import simulate
from pfctl.spec import InitialState


@pytest.fixture(scope="module")
def circle(config_design):
    spec, design = config_design("paper_circle")
    ves = V.from_spec(spec.vessel)
    law = KinematicLaw.from_spec(spec.guidance)
    path = paths.from_spec(spec.path)
    al = Allocator(ves.thrusters, ves.tau_max)
    env = E.compute(design, ves, path, law, al)
    return dict(spec=spec, design=design, ves=ves, law=law, path=path, al=al, env=env)


def _run(c, eta, nu):
    spec = c["spec"]
    ini = InitialState(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                       u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    sp = spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"initial": ini})})
    return simulate(sp, c["design"])


@pytest.mark.slow
def test_level_and_limits(circle):
    env = circle["env"]
    assert env.level == min(env.limits.values()) and env.level > 0
    assert env.binding == "thrust"
    assert np.all(env.thrust_bound < 1 - E.SAT_RTOL)
    assert E.not_covered(circle["spec"]) == []
    a = circle["design"].attrs
    assert np.sqrt(2 * env.level) <= min(a["R_y"], a["R_s"])  # inside C.1's region


def test_force_split_reproduces_the_controllers_command(circle):
    """f0 + H(p) z + z_u c equals T^+ tau_cmd of Controller.command: every term of the
    command (K z, phi_dot, -A phi, the coupling) is in the bound's decomposition."""
    c, law, path = circle, circle["law"], circle["path"]
    m = E._model(c["design"], c["ves"], law, c["al"])
    rng = np.random.default_rng(5)
    n = 500
    s1, y1 = rng.uniform(-30, 30, n), rng.uniform(-60, 60, n)
    e = rng.uniform(-0.5, 0.5, n)
    z = rng.uniform(-1, 1, (n, 3)) * [0.3, 0.1, 0.005]
    s = rng.uniform(0, path.length, n)
    eta, nu = E.state_from_errors(law, path, s, s1, y1, e, z)
    tau = m.ctrl.command(eta, nu, s, path)["tau_cmd"]
    f_ref = tau @ c["al"].T_pinv.T
    f0, H, cz = E.force_terms(m, s1, y1, e, path.curvature(s)[0])
    lam = (nu[:, 0] - m.ctrl.p_min) / (m.ctrl.p_max - m.ctrl.p_min)
    Hp = (1 - lam)[:, None, None] * H[:, 0] + lam[:, None, None] * H[:, 1]
    f = f0 + np.einsum("ntj,nj->nt", Hp, z) + z[:, :1] * cz
    assert np.allclose(f, f_ref, rtol=1e-9, atol=1e-6 * np.abs(f_ref).max())


def test_one_dual_pass_and_the_expanded_z_bound_match_the_direct_forms(circle):
    """``kinematic_terms`` (four tangents in one dual pass) against four passes of the
    law's own ``phi_and_rate``, and ``bound_terms`` (the quadratic form expanded, no ``H``)
    against ``z_bound`` of the ``H`` stack, at random states on both sides of ``y1 = 0``."""
    c, law = circle, circle["law"]
    m = E._model(c["design"], c["ves"], law, c["al"])
    rng = np.random.default_rng(8)
    n = 400
    s1, y1, e = rng.uniform(-30, 30, n), rng.uniform(-60, 60, n), rng.uniform(-0.5, 0.5, n)
    kappa = 1 / 300
    psi_f, phi, g0, g, L = E.kinematic_terms(law, s1, y1, e, kappa)
    zero = 0.0 * s1

    def rate(nu):
        return law.phi_and_rate(s1, y1, psi_f, kappa + zero, zero, nu)[1][..., 2]

    assert np.array_equal(phi[:, 2], law.yaw_rate(s1, y1, psi_f, kappa)[0])
    assert np.array_equal(g0, rate(phi))
    for j in range(3):
        assert np.array_equal(g[:, j], rate(phi + np.eye(3)[j]) - g0)
    a_ref, b_ref = EL.z_bound(m, *EL.assemble(m, phi, g0, g, L))
    a, b = EL.bound_terms(m, phi, g0, g, L)
    assert np.array_equal(a, a_ref)
    assert np.allclose(b, b_ref, rtol=1e-12, atol=0)
    # a mutation must be seen: one column of the gradient dropped
    g2 = g.copy()
    g2[:, 1] = 0.0
    assert not np.allclose(EL.bound_terms(m, phi, g0, g2, L)[1], b_ref, rtol=1e-6)


def test_recheck_passes_and_bound_dominates_samples(circle):
    c = circle
    r = E.recheck(c["env"], c["design"], c["ves"], c["path"], c["law"], c["al"],
                  samples=20000, seed=11)
    assert r["ok"], r["checks"]
    # the bound is a bound, and not a loose one: sampled maximum within 15 % of it
    assert r["thrust_max"] <= c["env"].thrust_bound.max()
    assert r["thrust_max"] >= 0.85 * c["env"].thrust_bound.max()


def test_recheck_fails_for_an_enlarged_level(circle):
    c = circle
    r = E.recheck(c["env"], c["design"], c["ves"], c["path"], c["law"], c["al"],
                  samples=20000, seed=11, level=2.0 * c["env"].level)
    assert not r["ok"] and not r["checks"]["thrust"]
    assert r["thrust_max"] > 1.0


def test_recheck_fails_for_flipped_gains(circle):
    """Gains of the wrong sign (``W -> -W``, so ``F = A - B K``): the decrease and the
    invariance fail on the samples, through the controller's own command."""
    from dataclasses import replace

    c = circle
    d = replace(c["design"], W=-c["design"].W)
    r = E.recheck(c["env"], d, c["ves"], c["path"], c["law"], c["al"], samples=2000, seed=3)
    assert not r["checks"]["invariance"] and not r["checks"]["decrease"]


def _corners(b):
    signs = np.array(np.meshgrid(*[[1.0, -1.0]] * 6)).reshape(6, -1).T
    h = np.array([b["s1_max"], b["y1_max"], b["heading_error_max"],
                  *b["velocity_error_max"]])
    return signs * h, h


def test_box_is_inside_and_tight(circle):
    """The largest-volume box of S_c: every corner has V1 <= c, the worst exactly c (half
    of c to the kinematic errors, half to the velocity error), and a perturbed shape of
    the z half-widths has no more volume. The reported box lies inside it."""
    from pfctl.envelope.level import _box

    env, law = circle["env"], circle["law"]
    b = _box(env.level, law, env.P, env.mu)
    X, h = _corners(b)
    V = (0.5 * X[:, 0] ** 2 + 0.5 * X[:, 1] ** 2 + 0.5 * X[:, 2] ** 2 / law.gamma
         + env.mu * np.einsum("ni,ij,nj->n", X[:, 3:], env.P, X[:, 3:]))
    assert V.max() <= env.level
    assert V.max() >= env.level * (1 - 1e-6)
    vol = np.prod(h)
    signs = np.sign(X)
    for k in range(3, 6):
        for f in (1.05, 0.95):
            g = h.copy()
            g[k] *= f
            z = [max(abs((sg[3:] * g[3:]) @ env.P @ (sg[3:] * g[3:])) for sg in signs)]
            scale = np.sqrt(0.5 * env.level / (env.mu * z[0]))
            assert np.prod(g[:3]) * np.prod(g[3:] * scale) <= vol * (1 + 1e-6)
    r, _ = _corners(env.box)
    assert np.all(np.abs(r) <= np.abs(X) * (1 + 1e-12))


def test_reported_box_is_safe_for_starts_built_at_any_target(circle):
    """The reported box's corners, placed at targets all along the path (s1 included) and
    re-errored at the closest point as the simulation starts them, are inside S_c; with
    s1_max of the volume-optimal box (the shrink undone) some corner is not, so the
    shrink is needed and the check can fail."""
    from pfctl.envelope.level import _box

    env, law, path = circle["env"], circle["law"], circle["path"]

    def worst(b):
        X, _ = _corners(b)
        out = 0.0
        for s in np.linspace(0, path.length, 13)[:-1] + 7.0:
            eta, nu = E.state_from_errors(law, path, np.full(len(X), s), X[:, 0], X[:, 1],
                                          X[:, 2], X[:, 3:])
            out = max(out, float(np.max(env.V1(*E.errors_at_closest(env, path, eta, nu)))))
        return out / env.level

    assert worst(env.box) <= 1.0
    assert env.box_s1_factor < 1.0
    undone = dict(env.box, s1_max=_box(env.level, law, env.P, env.mu)["s1_max"])
    assert worst(undone) > 1.0


@pytest.mark.parametrize("seed", [101, 202, 303])
def test_random_starts_inside_the_box_are_certified(circle, seed):
    """Starts drawn in the box: inside, no saturated sample, applied thrust within the
    limits, convergence, and V1 non-increasing along the run."""
    c = circle
    env, law, path = c["env"], c["law"], c["path"]
    rng = np.random.default_rng(seed)
    b = env.box
    y1 = rng.uniform(-1, 1) * b["y1_max"]
    e = rng.uniform(-1, 1) * b["heading_error_max"]
    z = rng.uniform(-1, 1, 3) * np.asarray(b["velocity_error_max"])
    s1 = rng.uniform(-1, 1) * b["s1_max"]
    s = rng.uniform(0, path.length)
    eta, nu = E.state_from_errors(law, path, s, s1, y1, e, z)
    assert E.start_inside(env, path, eta, nu)
    tr = _run(c, eta, nu)
    assert tr.attrs["status"] == "completed"
    assert int(tr["saturated"].sum()) == 0
    assert np.all(np.abs(tr["thrust"]) < c["ves"].thrusters.f_max)
    assert abs(tr["errors"][-1, 1]) < 1e-3
    assert np.all(np.diff(tr["V1"]) <= 1e-9 * tr["V1"][0])
    assert tr["V1"][0] <= env.level * (1 + 1e-6)


def test_starts_outside_report_false(circle):
    c = circle
    env, law, path = c["env"], c["law"], c["path"]
    i0 = c["spec"].simulation.initial  # the shipped 350 m start
    assert not E.start_inside(env, path, [i0.x, i0.y, i0.psi], [i0.u, i0.v, i0.r])
    y = env.per_axis["y1_max"]
    for k, inside in ((0.99, True), (1.01, False)):
        eta, nu = E.state_from_errors(law, path, 0.0, 0.0, k * y, 0.0, np.zeros(3))
        assert E.start_inside(env, path, eta, nu) is inside


def test_boundary_curve_is_the_level(circle):
    env, law = circle["env"], circle["law"]
    bd = E.boundary_y1_psi(env)
    for psi in (bd["psi_f_upper"], bd["psi_f_lower"]):
        V = law.V(0.0 * bd["y1"], bd["y1"], psi)
        assert np.allclose(V, env.level, rtol=1e-9)
    Vb = law.V(0.0 * bd["box_y1"], bd["box_y1"], bd["box_psi_f_upper"])
    assert np.all(Vb < env.level)


@pytest.mark.slow
def test_level_shrinks_when_thrusters_are_weaker(circle):
    """Halving every thruster limit must lower the certified level (the bound is not
    blind to capacity)."""
    from dataclasses import replace

    c = circle
    thr = c["ves"].thrusters
    weak = replace(thr, K=0.5 * thr.K)
    al = Allocator(weak, V.capacity(weak))
    env = E.compute(c["design"], c["ves"], c["path"], c["law"], al, n=21)
    assert env.level < 0.5 * c["env"].level
    r = E.recheck(env, c["design"], c["ves"], c["path"], c["law"], al, samples=5000)
    assert r["ok"]


def test_controller_matches_the_simulated_loop(circle):
    """The envelope's Controller is the one the simulation builds (same command)."""
    from pfctl.simulate import build_loop

    c = circle
    loop = build_loop(c["spec"], c["design"])
    m = E._model(c["design"], c["ves"], c["law"], c["al"])
    assert isinstance(loop.controller, Controller)
    eta, nu = E.state_from_errors(c["law"], c["path"], 10.0, 1.0, 3.0, 0.02,
                                  [0.01, 0.0, 0.0])
    a = loop.controller.command(eta, nu, 10.0, c["path"])["tau_cmd"]
    b = m.ctrl.command(eta, nu, 10.0, c["path"])["tau_cmd"]
    assert np.allclose(a, b, rtol=1e-12)


def test_verify_block_for_the_shipped_run(circle):
    """The block verify writes: the issue's keys, the shipped start reported outside, and
    a run started inside passing the trajectory checks."""
    c = circle
    block, status, summary = E.verify_block(c["design"], c["spec"], env=c["env"],
                                            samples=2000)
    for k in ("y1_max", "s1_max", "heading_error_max", "velocity_error_max",
              "start_inside"):
        assert k in block
    assert len(block["velocity_error_max"]) == 3
    json.dumps(block)  # plain JSON types, as verify.json needs
    assert status == "pass" and block["start_inside"] is False and "outside" in summary
    # the shipped run (350 m out) enters the envelope later and is certified from there
    ship = simulate(c["spec"], c["design"])
    block, status, summary = E.verify_block(c["design"], c["spec"], sim=ship.data,
                                            env=c["env"], samples=2000)
    t_in = block["run"]["enters_envelope_at"]
    assert status == "pass" and 150 < t_in < 250 and "enters" in summary
    assert ship["V1"][ship["t"] == t_in][0] <= c["env"].level < ship["V1"][0]
    env, law, path = c["env"], c["law"], c["path"]
    eta, nu = E.state_from_errors(law, path, 0.0, 0.0, 0.5 * env.box["y1_max"],
                                  -0.5 * env.box["heading_error_max"], np.zeros(3))
    spec = c["spec"]
    ini = InitialState(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                       u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    sp = spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"initial": ini})})
    tr = simulate(sp, c["design"])
    block, status, _ = E.verify_block(c["design"], sp, sim=tr.data, env=env, samples=2000)
    assert block["start_inside"] is True and status == "pass"
    assert block["run"]["saturated_samples"] == 0
    # a tampered trajectory (one saturated sample) starting inside is a failure
    bad = dict(tr.data, saturated=tr.data["saturated"].copy())
    bad["saturated"][5] = True
    assert E.verify_block(c["design"], sp, sim=bad, env=env, samples=2000)[1] == "fail"


def test_specs_the_certificate_does_not_cover(circle):
    """The paper's law or approach sign: not applicable (keys None, start not inside); a
    current or the truth plant: computed for the model, start reported not inside."""
    c = circle
    spec, sim = c["spec"], c["spec"].simulation
    for sp in (spec.model_copy(update={"simulation": sim.model_copy(update={"law": "paper"})}),
               spec.model_copy(update={"guidance": spec.guidance.model_copy(
                   update={"approach_sign": "paper"})})):
        block, status, summary = E.verify_block(c["design"], sp)
        assert E.LAW_REASON in block["not_covered"] and block["y1_max"] is None
        assert status == "pass" and summary.startswith("not applicable")
    cur = sim.plant.model_copy(update={"current": sim.plant.current.model_copy(
        update={"speed": 0.3})})
    sp = spec.model_copy(update={"simulation": sim.model_copy(update={"plant": cur})})
    assert E.not_covered(sp) == ["current is not covered (use simulation.law: feedforward_current)"]
    eta, nu = E.state_from_errors(c["law"], c["path"], 0.0, 0.0, 1.0, 0.0, np.zeros(3))
    ini = InitialState(x=float(eta[0]), y=float(eta[1]), psi=float(eta[2]),
                       u=float(nu[0]), v=float(nu[1]), r=float(nu[2]))
    sp = sp.model_copy(update={"simulation": sp.simulation.model_copy(
        update={"initial": ini})})
    block, _, _ = E.verify_block(c["design"], sp, env=c["env"], samples=1000)
    assert block["start_inside"] is False and block["y1_max"] > 0


def test_cell_bound_against_dense_sampling(circle):
    """Random points in every kept cell (8 per cell, ~3e5 points, both y1 halves) stay
    below the cell bound; the vertex maximum alone (margin removed) is exceeded somewhere,
    so the margin is needed and the check can fail. On paper_circle the sample uses about
    5 % of the margin (``used``): halving the safety factor would still pass here."""
    from pfctl.envelope.cellcheck import dense_check

    c = circle
    m = E._model(c["design"], c["ves"], c["law"], c["al"])
    r = dense_check(m, c["env"].level, float(c["path"].k[0]), 41, per_cell=8, seed=13)
    assert r["violations"] == 0 and r["used"] <= 1.0
    assert r["used"] > 0.0  # without the margin the bound fails on the sample
    assert r["points"] > 1e5


@pytest.mark.parametrize("slope", [0.2, 0.5, 1.5])
def test_coarse_level_matches_a_bisection_on_a_power_law(slope):
    """``_coarse_level`` (Newton steps down from ``hi``, then the bracket) against the
    closed-form crossing of ``bound(c) = (c / c0)^slope`` and against ``_bisect`` on the
    same predicate: certified, within ``rtol`` of the crossing, in fewer evaluations."""
    c0, limit = 37.0, 1 - E.SAT_RTOL
    calls = []

    def bound(c):
        calls.append(c)
        return (c / c0) ** slope

    root = c0 * limit ** (1 / slope)
    got = ES.coarse_level(bound, 5000.0, limit, rtol=1e-2)
    n_new = len(calls)
    assert bound(got) < limit and got >= root * (1 - 1e-2)
    calls.clear()
    ref = ES.bisect(lambda c: bound(c) < limit, 5000.0, rtol=1e-2)
    assert abs(got - ref) <= 1e-2 * root and n_new < len(calls)
    assert ES.coarse_level(bound, 10.0, limit) == 10.0  # hi certified: hi itself


def test_per_thruster_newton_finds_the_crossing_of_the_maximum_of_two_power_laws():
    """``_predicted_level_rows`` against the closed form: two thrusters with bounds
    ``(c / c_i)^s_i`` whose maximum has a kink below the crossing (the first thruster binds
    below it, the second at it); the level is certified, within ``btol`` of the limit (or
    ``rtol`` of the crossing), and found in no more evaluations than the Newton step on the
    maximum (``_predicted_level``) takes."""
    limit, c1, s1, c2, s2 = 1 - E.SAT_RTOL, 120.0, 0.3, 80.0, 1.1
    calls = []

    def rows(c):
        calls.append(c)
        return np.array([(c / c1) ** s1, (c / c2) ** s2])

    root = min(c1 * limit ** (1 / s1), c2 * limit ** (1 / s2))
    assert (40.0 / c1) ** s1 > (40.0 / c2) ** s2  # the kink: thruster 1 binds at 40
    got = ES.predicted_level_rows(rows, 100.0, np.array([0.5, 0.5]), 1e4, limit)
    n_rows = len(calls)
    assert rows(got).max() < limit
    assert rows(got).max() >= limit * (1 - 1e-3) or got >= root * (1 - 5e-3)
    calls.clear()
    ES.predicted_level(lambda c: float(rows(c).max()), 100.0, 0.5, 1e4, limit)
    assert n_rows <= len(calls)
    assert ES.predicted_level_rows(rows, 5.0, np.array([0.5, 0.5]), 10.0, limit) == 10.0


@pytest.mark.slow
def test_quick_proof_of_design_implies_the_standard_proof_of_verify(circle):
    """``quick_proof`` (half the start grid, one more bisection) proves the level
    ``pfctl design`` stores; the standard proof that verify runs at the stored level holds
    wherever the quick one does (nested cells, inclusion-monotone enclosures), here at the
    level and just above; at twice the level both refute it."""
    c = circle
    m = E._model(c["design"], c["ves"], c["law"], c["al"])
    curv, lvl = c["env"].curvatures, c["env"].level
    for k in (1.0, 1.002):
        q = EL.quick_proof(m, k * lvl, curv, 41)
        if q[1]:
            assert EL.rigorous_bound(m, k * lvl, curv, 41)[1]
    assert EL.quick_proof(m, lvl, curv, 41)[1]
    assert not EL.quick_proof(m, 2 * lvl, curv, 41)[1]
    assert not EL.rigorous_bound(m, 2 * lvl, curv, 41)[1]


def test_needed_nodes_are_exactly_what_the_kept_cells_read():
    """level.needed_nodes: NaN on every other node leaves the kept cells' bounds bitwise
    as they were, and NaN on any one needed node reaches some kept cell (it is not
    larger than it must be)."""
    n = 11
    xs, ys = np.linspace(-1, 1, n), np.linspace(0, 1, n // 2 + 1)
    lo = [np.where(v[:-1] * v[1:] <= 0, 0.0, np.minimum(v[:-1]**2, v[1:]**2)) for v in (xs, ys)]
    keep = (lo[0][:, None, None] + lo[1][None, :, None] + lo[0][None, None, :]) < 1.0
    need = EL.needed_nodes(keep)
    assert need.shape == (n, n // 2 + 1, n) and 0 < need.sum() < need.size
    F = np.random.default_rng(2).random(need.shape + (2,))
    ref = EL._cell_bound(F)
    G = np.where(need[..., None], F, np.nan)
    got = EL._cell_bound(G)
    for a, b in zip(ref, got):
        assert np.array_equal(a[keep], b[keep])
    for idx in np.argwhere(need)[::7]:
        H = F.copy()
        H[tuple(idx)] = np.nan
        assert np.isnan(EL._cell_bound(H)[0][keep]).any()


def test_grid_bound_nodes_in_chunks_match_one_pass(circle):
    """level.node_bounds (chunks of NODE_CHUNK nodes) against one pass of
    kinematic_terms + bound_terms over all nodes: bitwise."""
    c, law = circle, circle["law"]
    m = E._model(c["design"], c["ves"], law, c["al"])
    rng = np.random.default_rng(4)
    n = 2 * EL.NODE_CHUNK + 17
    s1, y1, e = rng.uniform(-12, 12, n), rng.uniform(1e-9, 12, n), rng.uniform(-0.1, 0.1, n)
    a, b = EL.node_bounds(m, s1, y1, e, 1 / 300)
    a_ref, b_ref = EL.bound_terms(m, *E.kinematic_terms(law, s1, y1, e, 1 / 300)[1:])
    assert np.array_equal(a, a_ref) and np.array_equal(b, b_ref)


def test_grid_bound_non_finite_node_is_no_bound(circle, monkeypatch):
    """A NaN that reaches a kept cell makes the grid bound +inf (nothing certified), never
    a silently smaller bound (np.argmax picks the NaN and ``NaN > b`` is False: review)."""
    c = circle
    m = E._model(c["design"], c["ves"], c["law"], c["al"])
    level = 10.0  # [m^2]; the grid is scaled to the level set, any level will do
    good, _ = EL._grid_bound(m, level, 1 / 300, 11)
    assert np.isfinite(good).all() and (good > 0).all()
    real = EL.node_bounds

    def spoiled(*args):
        a, b = real(*args)
        a = a.copy()
        a[:: max(1, len(a) // 50)] = np.nan  # 2 % of the nodes a kept cell reads
        return a, b

    monkeypatch.setattr(EL, "node_bounds", spoiled)
    bad, share = EL._grid_bound(m, level, 1 / 300, 11)
    assert np.isinf(bad).all() and (share == 1.0).all()
