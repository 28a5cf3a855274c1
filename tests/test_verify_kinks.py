"""verify's closed-loop solution check at kinks that fall between two samples, and on
small states (docs/theory.md sec. 6.11): the two false `fail`s of sweep_mc at 1e5
scenarios, kept as regression cases."""

from pathlib import Path

import numpy as np
import yaml

from pfctl.verify.recompute import kinks, y1_crossings

ROOT = Path(__file__).resolve().parents[1]

# sweep_mc (configs/sweep_mc.yaml, seed 2005) at 100 000 samples: scenario 12846 crosses
# the path twice between the samples at 214.0 and 214.5 s; scenario 70613 has a sway
# velocity of ~5e-3 m/s whose cubic-Hermite samples were 1e3 tolerances off (now the
# method's continuous extension). Values: M_scale, D_scale, x, y, psi_deg, current.
SCENARIOS = {
    12846: ([1.1555536452224673, 0.8698475145719589, 1.1526702353709686],
            [1.148609990381385, 0.8987625054697264, 0.8482702237400466],
            -658.3427125005095, -37.71611630504983, 4.576344680298739,
            0.05724824609255071, 203.97214778753775),
    70613: ([1.0914283926203994, 0.8043887188446937, 1.1655250744397967],
            [1.086549733940751, 1.096505083248788, 0.8202305319935307],
            -659.3484749735929, 26.22916063186483, -11.74932638291326,
            0.253377815833499, 39.85926501746506),
}


def test_double_crossing_between_samples_is_a_kink():
    # y1 = (t - 0.3)(t - 0.7) crosses zero twice inside [0, 1], not in [1, 2]; both ends of
    # the first interval are positive, so the end signs alone miss it.
    t = np.array([0.0, 1.0, 2.0])
    y = (t - 0.3) * (t - 0.7)
    yd = 2 * t - 1.0
    assert list(y1_crossings(t, y, yd)) == [True, False]
    # lifted clear of zero: no crossing; a single crossing is found as well
    assert list(y1_crossings(t, y + 0.05, yd)) == [False, False]
    assert list(y1_crossings(t, t - 0.5, np.ones(3))) == [True, False]
    rec = {"t": t, "errors": np.column_stack([0 * t, y, 0 * t]),
           "saturated": np.zeros(3, bool)}
    jumps = np.zeros(3, bool)
    assert not kinks(rec, jumps).any()  # without the rate: the end signs only
    assert list(kinks(rec, jumps, y1_dot=yd)) == [True, False]


def test_y1_rate_is_the_derivative_of_the_recorded_y1(config_run):
    from pfctl.closedloop import IX_S
    from pfctl.io import hdf5
    from pfctl.simulate import build_loop
    from pfctl.verify.recompute import state_rows, y1_rate

    run = config_run("paper_circle")
    design, _ = hdf5.read_design(run / "design.h5")
    sim = hdf5.read_sim(run / "sim.h5").data
    from pfctl.io.yamlspec import load_spec

    spec, _ = load_spec(ROOT / "configs" / "paper_circle.yaml")
    loop = build_loop(spec, design)
    X, _ = state_rows(loop, sim)
    loop = loop.started(X[0])
    rec = dict(sim, kappa=loop.path.curvature(sim["s"]))
    rate = y1_rate(rec, loop.rhs(X), IX_S)
    t, y1 = sim["t"], sim["errors"][:, 1]
    fd = np.gradient(y1, t, edge_order=2)
    inner = slice(10, -10)
    scale = np.abs(rate[inner]).max()
    assert np.abs(rate[inner] - fd[inner]).max() < 5e-4 * scale


def _scenario_run(tmp_path, config_design, k):
    from pfctl import workflows
    from pfctl.io import hdf5

    _, d = config_design("paper_circle")
    spec = yaml.safe_load((ROOT / "configs" / "paper_circle.yaml").read_text())
    M, D, x, y, psi, speed, direction = SCENARIOS[k]
    sim = spec["simulation"]
    sim["plant"] = {"model": "truth", "M_scale": M, "D_scale": D,
                    "current": {"speed": speed, "direction_deg": direction}}
    sim["rtol"], sim["atol"] = 1e-8, 1e-10
    sim["initial"].update(x=x, y=y, psi_deg=psi)
    run = tmp_path / f"s{k}"
    run.mkdir()
    hdf5.write_design(run / "design.h5", d, yaml.safe_dump(spec))
    workflows.run_simulation(run, plot=False)
    checks, _ = workflows.run_verify(run)
    return {c.name: c for c in checks}


def test_the_sweep_scenarios_that_failed_now_solve_the_loop(tmp_path, config_design):
    for k in SCENARIOS:
        c = _scenario_run(tmp_path, config_design, k)["closed-loop solution"]
        assert c.status == "pass", (k, c.summary)
        # the defect is that of the integration now, far inside the limit of 1e3
        assert c.detail["max_defect_smooth"] < 100, (k, c.summary)


def test_noise_level_crossings_open_no_window(config_run):
    """straight_line settles to |y1| ~ 1e-8 m and its y1 changes sign at noise level
    between 463 and 584 s: those are not kinks (the jump of nu_dot at a crossing goes
    with y1_dot^2), so a 1 m edit of one position there still fails the solution check
    (with a window per noise crossing it passed)."""
    from pfctl import workflows
    from pfctl.io.hdf5 import read_sim
    from pfctl.simulate import build_loop
    from pfctl.trajectory import record
    from pfctl.verify.recompute import state_rows
    from pfctl.verify.run import verify_run

    run = config_run("straight_line")
    spec, d, _ = workflows.load_run_design(run)
    traj = read_sim(run / "sim.h5")
    sol = {c.name: c for c in verify_run(spec, d, traj.data, traj.attrs)}
    assert sol["closed-loop solution"].status == "pass"
    assert sol["closed-loop solution"].detail["kink_intervals"] <= 3
    loop = build_loop(spec, d)
    X0, _ = state_rows(loop, traj.data)
    loop = loop.started(X0[0])
    t = traj.data["t"]
    for t_edit in (465.0, 520.0, 580.0):
        X = X0.copy()
        X[int(np.searchsorted(t, t_edit)), 0] += 1.0
        rec = record(loop, [(t, X)])[0]
        c = {c.name: c for c in verify_run(spec, d, rec, traj.attrs)}["closed-loop solution"]
        assert c.status == "fail", (t_edit, c.summary)
