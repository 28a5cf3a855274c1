"""The current-compensating law wired into pfctl (simulation.law: feedforward_current):
runs through pfctl's own simulate and verify (pfctl/verify/current.py) on
configs/current_circle.yaml, held-out constant currents, a slowly turning current against
the explicit ultimate bound, estimate convergence on a circle and on a straight line, and
mutations that verify must catch."""

import copy
import math

import numpy as np
import pytest

from pfctl.io import hdf5
from pfctl.io.yamlspec import parse_yaml
from pfctl.kernel import uncovered
from pfctl.simulate import build_loop, simulate
from pfctl.verify.checks import overall
from pfctl.verify.current import observer_closed_form
from pfctl.verify.run import verify_run

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


@pytest.fixture(scope="module")
def base(configs_dir):
    return parse_yaml((configs_dir / "current_circle.yaml").read_text())


@pytest.fixture(scope="module")
def design(config_design):
    return config_design("current_circle")[1]


def variant(make_spec, base, **plant_current):
    d = copy.deepcopy(base)
    d["simulation"]["plant"]["current"] = plant_current
    return d


def run_and_verify(spec, design):
    traj = simulate(spec, design)
    checks = verify_run(spec, design, traj.data, traj.attrs)
    return traj, {c.name: c for c in checks}, overall(checks)


def raw_y1(traj, path):
    """|y1| of the last sample from the raw eta: distance to the path's closest point."""
    q = traj.eta[-1, :2]
    return float(np.linalg.norm(q - path.point(path.closest(q))))


def test_current_circle_passes_from_the_cli(cli, configs_dir, tmp_path):
    out = tmp_path / "cc"
    assert cli("design", str(configs_dir / "current_circle.yaml"), "--out",
               str(out)).exit_code == 0
    assert cli("simulate", str(out), "--no-plot").exit_code == 0
    r = cli("verify", str(out))
    assert r.exit_code == 0, r.stdout
    import json

    v = json.loads((out / "verify.json").read_text())
    est = next(c for c in v["checks"] if c["name"] == "current estimate")
    assert est["detail"]["estimate_final_error"] < 1e-4
    traj = hdf5.read_sim(out / "sim.h5")
    # s, k0, the current observer (4), the bias observer's nu_hat (3) and f_hat (3)
    assert traj.xc.shape[1] == 12 and traj.Vc_hat.shape == (len(traj.t), 2)
    assert traj.attrs["integrator_rhs"] == "reference"
    np.testing.assert_array_equal(traj.xc[:, 4:6], traj.Vc_hat)
    np.testing.assert_array_equal(traj.xc[0, 2:4], traj.eta[0, :2])  # q_hat(0) = q(0)
    np.testing.assert_array_equal(traj.xc[0, 6:9], traj.nu[0])  # nu_hat(0) = nu(0)
    # nominal plant: no bias, and the estimate stays at 0 (to the integrator's error)
    assert np.max(np.abs(traj.xc[:, 9:] / traj.attrs["tau_max"])) < 1e-6
    c = next(c for c in v["checks"] if c["name"].startswith("V_T along"))
    assert c["detail"]["bias_observer"] and c["detail"]["beta_b"] > 0


def test_current_circle_final_error_and_force(make_spec, base, design):
    spec = make_spec(base)
    traj, checks, status = run_and_verify(spec, design)
    assert status == "pass", {k: c.summary for k, c in checks.items()}
    loop = build_loop(spec, design)
    assert raw_y1(traj, loop.path) < 0.1
    assert np.max(np.abs(traj.tau) / loop.vessel.tau_max) < 1.0
    assert uncovered(loop) is not None  # the kernel does not carry the observer


@pytest.mark.parametrize("speed, direction_deg", [(0.45, 200.0), (0.17, -110.0),
                                                  (0.5, 13.0)])
def test_held_out_constant_currents_pass(make_spec, base, design, speed, direction_deg):
    spec = make_spec(variant(make_spec, base, speed=speed, direction_deg=direction_deg))
    traj, checks, status = run_and_verify(spec, design)
    assert status == "pass", {k: c.summary for k, c in checks.items()}
    assert raw_y1(traj, build_loop(spec, design).path) < 0.1
    assert checks["performance"].detail["peak_force_over_capacity"] < 1.0


def test_current_beyond_current_max_is_not_certified(make_spec, base, design):
    spec = make_spec(variant(make_spec, base, speed=0.55, direction_deg=60.0))
    _, checks, status = run_and_verify(spec, design)
    assert status == "fail"
    assert "not certified" in checks["V_T along trajectory (current law)"].summary


def test_estimate_mutation_is_caught(make_spec, base, design):
    d = copy.deepcopy(base)
    # the estimate and the recorded signals are under test, not the envelope (its level
    # search was two thirds of the time; tests/test_envelope_current.py)
    d.setdefault("verify", {})["envelope"] = False
    spec = make_spec(d)
    traj = simulate(spec, design)
    data = dict(traj.data)
    # verify re-derives Vc_hat from the observer states in xc (s, q_hat, V_hat): the
    # 0.1 % wrong estimate is put in the states, and the edited dataset alone is caught
    # as a recorded signal that its states do not give
    data["xc"] = data["xc"].copy()
    data["xc"][:, 3:5] *= 1.001
    data["Vc_hat"] = data["Vc_hat"] * 1.001  # a 0.1 % wrong estimate
    checks = {c.name: c for c in verify_run(spec, design, data, traj.attrs)}
    assert checks["current estimate"].status == "fail"
    data = dict(traj.data)
    data["V_T_dot"] = data["V_T_dot"] * 1.1  # a 10 % wrong certificate rate
    checks = {c.name: c for c in verify_run(spec, design, data, traj.attrs)}
    assert checks["recorded signals"].status == "fail"  # the rate is recomputed
    assert checks["recorded signals"].where.startswith("V_T_dot")
    assert checks["V_T_dot vs numerical derivative"].status == "pass"
    assert checks["current estimate"].status == "pass"


@pytest.mark.slow
def test_turning_current_is_bounded_by_the_explicit_bound(make_spec, base, design):
    """0.4 m/s turning at 2.5e-4 rad/s (|V_c'| = 1e-4 m/s^2), 700 s: verify says bounded
    with the nested ultimate bound; the run stays below it, the observer error below
    (2/w) rate."""
    d = variant(make_spec, base, speed=0.4, direction_deg=60.0, turn_rate=2.5e-4)
    d["design"]["current_rate_max"] = 1e-4
    d["simulation"]["t_final"] = 700.0
    spec = make_spec(d)
    traj, checks, status = run_and_verify(spec, design)
    vt = checks["V_T along trajectory (current law)"]
    assert status == "bounded" and vt.status == "bounded", vt.summary
    bound = vt.detail["y1_max"]
    last = traj.t >= traj.t[-1] - 300.0
    y1_run = float(np.max(np.abs(traj.errors[last, 1])))
    assert y1_run <= bound
    assert 0.5 < bound < 50.0  # explicit, finite, and not vacuous for a 300 m circle
    err = np.linalg.norm(traj.Vc - traj.Vc_hat, axis=1)[last]
    assert np.max(err) <= 2 / 0.05 * 1e-4 * (1 + 1e-6)
    assert np.max(err) > 0.9 * 2 / 0.05 * 1e-4  # the observer bound is tight
    # the true current does turn at the given rate
    ang = np.unwrap(np.arctan2(traj.Vc[:, 1], traj.Vc[:, 0]))
    assert math.isclose(ang[-1] - ang[0], 2.5e-4 * traj.t[-1], rel_tol=1e-9)
    # a rate above design.current_rate_max is not covered
    d["design"]["current_rate_max"] = 5e-5
    _, checks2, status2 = run_and_verify(make_spec(d), design)
    assert status2 == "fail"


def test_estimate_converges_on_the_circle_as_the_closed_form(make_spec, base, design):
    spec = make_spec(base)
    traj = simulate(spec, design)
    loop = build_loop(spec, design)
    ref = observer_closed_form(loop.current_law.observer, traj.t, traj.Vc[0])
    np.testing.assert_allclose(traj.Vc - traj.Vc_hat, ref, atol=1e-6)
    assert np.linalg.norm(traj.Vc[-1] - traj.Vc_hat[-1]) < 1e-5 * 0.3


def test_straight_line_estimates_both_components(make_spec, configs_dir, base, config_design):
    """On a straight line both components of the current are estimated (the observer uses
    the NED position, not the path errors): along- and cross-track."""
    d = copy.deepcopy(parse_yaml((configs_dir / "straight_line.yaml").read_text()))
    d["design"].update(current_max=0.5)
    d["simulation"]["law"] = "feedforward_current"
    d["simulation"]["t_final"] = 500.0
    d["simulation"]["plant"] = {"model": "nominal",
                                "current": {"speed": 0.35, "direction_deg": 110.0}}
    # The estimator is under test, not the envelope (tests/test_envelope_current.py): its
    # level search on this design would double the test's time.
    d.setdefault("verify", {})["envelope"] = False
    spec = make_spec(d)
    design = config_design("straight_line")[1]
    traj, checks, status = run_and_verify(spec, design)
    assert status == "pass", {k: c.summary for k, c in checks.items()}
    hc = float(traj.path_heading[-1])
    R = np.array([[np.cos(hc), np.sin(hc)], [-np.sin(hc), np.cos(hc)]])
    along, cross = R @ (traj.Vc[-1] - traj.Vc_hat[-1])
    c_s, c_y = R @ traj.Vc[-1]
    assert abs(c_s) > 0.1 and abs(c_y) > 0.1  # both components are present
    assert abs(along) < 1e-4 and abs(cross) < 1e-4
    assert raw_y1(traj, build_loop(spec, design).path) < 0.1


def test_current_max_must_leave_room_for_the_crab_angle(make_spec, base):
    from pfctl.errors import SpecError

    d = copy.deepcopy(base)
    d["design"]["current_max"] = 1.7
    with pytest.raises(Exception) as e:
        make_spec(d)
    assert "current_max" in str(e.value)
    assert SpecError is not None


def test_one_state_is_one_row_and_batches_equal_single_runs(make_spec, base, design):
    """The observer states through the vectorized loop: one state equals its row of a batch
    (different currents per row), and simulate_many equals simulate."""
    from pfctl.simulate import simulate_many

    specs = [make_spec(variant(make_spec, base, speed=sp, direction_deg=dg))
             for sp, dg in ((0.3, 60.0), (0.45, 200.0))]
    loop = build_loop(specs[0], design).for_rows([None, None],
                                                 [[0.15, 0.26], [-0.42, -0.15]])
    rng = np.random.default_rng(4)
    X = loop.initial_state(np.array([[-650.0, 0.0, 0.0], [-600.0, 40.0, 0.5]]),
                           np.array([[2.0, 0.0, 0.0], [1.8, 0.1, 0.01]]))
    X[:, loop.ix_obs] += rng.normal(0, [5, 5, 0.2, 0.2, 0.05, 0.05, 1e-3, 1e-3, 1e-3, 1e-4],
                                    (2, 10))  # q_hat, V_hat, nu_hat, b_hat
    rows = loop.rhs(X)
    for k in range(2):
        np.testing.assert_allclose(loop.take(np.array([k])).rhs(X[k]), rows[k], rtol=1e-12,
                                   atol=1e-15)
    trajs = simulate_many(specs, design)
    for s, tr in zip(specs, trajs):
        single = simulate(s, design)
        np.testing.assert_allclose(tr.eta, single.eta, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(tr.Vc_hat, single.Vc_hat, rtol=1e-6, atol=1e-8)


def test_truth_plant_is_bounded_by_the_residual_after_the_bias_estimate(make_spec, base,
                                                                         design):
    """Truth plant with model errors, constant current (sec. 9.11): verify says `bounded`
    with the a posteriori residual level, the run stays below it, and the residual is the
    one left after the bias estimate: without the observer (the mutation) the measured
    mismatch d_P is far larger and the level with it."""
    out = {}
    for on in (True, False):
        d = copy.deepcopy(base)
        d["design"]["bias_observer"]["enabled"] = on
        d["simulation"]["t_final"] = 900.0
        d["simulation"]["plant"] = {"model": "truth", "M_scale": [1.15, 0.85, 1.2],
                                    "D_scale": [0.8, 1.2, 0.9],
                                    "current": {"speed": 0.4, "direction_deg": 200.0}}
        # The residual level is under test, not the envelope (tests/test_envelope_current.py):
        # its level search, once per observer setting, was three quarters of the time.
        d.setdefault("verify", {})["envelope"] = False
        traj, checks, status = run_and_verify(make_spec(d), design)
        c = checks["V_T along trajectory (current law)"]
        out[on] = (status, c, traj)
    status, c, traj = out[True]
    assert status == "bounded", c.summary
    det = c.detail
    assert det["max_abs_y1_after_entry"] <= det["y1_max"]
    assert np.max(np.abs(traj.errors[traj.t >= 600, 1])) < 0.05  # the observer's effect
    off = out[False][1].detail
    assert off["d_P"] > 20 * det["d_P"], (off["d_P"], det["d_P"])
    assert np.max(np.abs(out[False][2].errors[traj.t >= 600, 1])) > 0.1
