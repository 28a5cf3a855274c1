"""The first-order and the a posteriori tail bounds on |y1| (pfctl/verify/linear_bound.py,
docs/theory.md sec. 6.5a), against runs: a bound below the observed tail maximum fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from pfctl.sweep.tasks import tail_ratios
from pfctl.verify.linear_bound import TAIL_FRACTION, error_flow, error_jacobian

pytestmark = pytest.mark.slow


def _run(tmp_path, plant):
    from pfctl import workflows

    root = Path(__file__).resolve().parents[1] / "configs"
    d = yaml.safe_load((root / "paper_circle.yaml").read_text())
    d["simulation"].update(rtol=1e-8, atol=1e-10, plant=plant)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(d))
    run = tmp_path / "run"
    workflows.run_design(cfg, run)
    workflows.run_simulation(run, plot=False)
    checks, _ = workflows.run_verify(run)
    return {c.name: c for c in checks}, run


def _tail_max(run):
    import h5py

    with h5py.File(run / "sim.h5") as f:
        t, y1 = f["sim"]["t"][:], np.abs(f["sim"]["errors"][:, 1])
    return float(y1[t >= t[-1] - TAIL_FRACTION * (t[-1] - t[0])].max()), t, y1


# S2 and S4 of docs/theory.md sec. 6.5a: inertia and damping errors with a current
SCENARIOS = [
    {"model": "truth", "M_scale": [1.2, 1.2, 1.2], "D_scale": [0.8, 0.8, 0.8],
     "current": {"speed": 0.3, "direction_deg": 90.0}},
    {"model": "truth", "M_scale": [1.2, 0.8, 1.0], "D_scale": [0.9, 1.1, 1.2],
     "current": {"speed": 0.3, "direction_deg": 0.0}},
]


@pytest.mark.parametrize("plant", SCENARIOS)
def test_tail_bound_holds_and_is_within_3x(tmp_path, plant):
    checks, run = _run(tmp_path, plant)
    chk = checks["V1 along trajectory"]
    assert chk.status == "bounded"  # V_res decides the status
    det = chk.detail
    observed, t, y1 = _tail_max(run)
    assert det["tail_abs_y1"] == pytest.approx(observed, rel=1e-12)
    assert observed <= det["y1_tail_bound"] <= 3 * observed
    assert det["y1_tail_bound"] == pytest.approx(det["y1_tail_transient"]
                                                 + det["y1_tail_forced"], rel=1e-12)
    assert det["y1_ultimate_bound"] > det["y1_tail_bound"]  # the sound V_res is looser
    r = tail_ratios(t, y1, {"y1_linear_bound": det["y1_linear_bound"],
                            "y1_tail_bound": det["y1_tail_bound"]})
    assert r["tail_abs_y1"] == pytest.approx(observed)
    assert r["tail_bound_ratio"] == pytest.approx(det["y1_tail_bound"] / observed)


def test_the_linear_model_input_is_the_runs_own_rate(circle_design):
    """w = xi_dot - A delta: with the exact rate of the nominal loop, the linear model plus
    w reproduces it; the remainder f(xi) - A delta is second order (a factor 4 for twice
    the offset), and a wrong rate (d dropped for an error plant) is seen as a different w."""
    from pfctl.io.hdf5 import read_design
    from pfctl.io.yamlspec import load_spec
    from pfctl.simulate import build_loop

    from conftest import CIRCLE

    design, _ = read_design(circle_design / "design.h5")
    spec, _ = load_spec(CIRCLE)
    loop = build_loop(spec, design)
    A, _, xi0 = error_jacobian(loop, 10.0)
    f = error_flow(loop, 10.0)
    rng = np.random.default_rng(3)
    e = rng.normal(size=6) * np.array([1.0, 1.0, 1e-2, 1e-2, 1e-2, 1e-4])
    r1 = f(xi0 + e, np.zeros((1, 5)))[0] - A @ e
    r2 = f(xi0 + 2 * e, np.zeros((1, 5)))[0] - A @ (2 * e)
    big = np.abs(r1) > 1e-9 * np.abs(A @ e).max()
    # second order: 4 in the kinematic rows; the nu_dot rows carry delta'', which jumps at
    # y1 = 0 (sec. 4.1), so higher-order terms show there: still far from a first-order 2
    ratio = r2[big] / r1[big]
    assert np.all(np.abs(ratio[:3] - 4) < 0.05) and np.all((ratio > 2.8) & (ratio < 5.5))
    # equilibrium: no rate at the path
    assert np.abs(f(xi0, np.zeros((1, 5)))).max() < 1e-9


def test_dropping_the_measured_input_breaks_the_bound(tmp_path):
    """Mutation: the same bound fed without the measured d (an error plant treated as the
    model) falls below what the run shows."""
    from pfctl.io.hdf5 import read_design, read_sim
    from pfctl.io.yamlspec import load_spec
    from pfctl.simulate import build_loop
    from pfctl.verify.linear_bound import tail_bound
    from pfctl.vessel import from_spec

    checks, run = _run(tmp_path, {"model": "truth", "M_scale": [1.2, 1.2, 1.2],
                                  "D_scale": [0.8, 0.8, 0.8]})
    det = checks["V1 along trajectory"].detail
    observed, t, _ = _tail_max(run)
    assert observed <= det["y1_tail_bound"]
    design, _ = read_design(run / "design.h5")
    spec, _ = load_spec(tmp_path / "c.yaml")
    traj = read_sim(run / "sim.h5")
    ves = from_spec(spec.vessel)
    loop = build_loop(spec.model_copy(update={"simulation": spec.simulation.model_copy(
        update={"plant": spec.simulation.plant.model_copy(update={"model": "nominal"})})}),
        design)
    tail = t >= t[-1] - TAIL_FRACTION * (t[-1] - t[0])
    zero = tail_bound(loop, spec, traj.data, np.zeros((len(t), 3)), tail, ves,
                      design.p_range)
    assert zero["y1_tail_bound"] < observed


def _circle_nominal_loop(circle_design):
    """The nominal loop verify's bounds linearize, for paper_circle's design."""
    from pfctl.io.hdf5 import read_design
    from pfctl.io.yamlspec import load_spec
    from pfctl.verify.linear_bound import nominal_loop

    from conftest import CIRCLE

    design, _ = read_design(circle_design / "design.h5")
    spec, _ = load_spec(CIRCLE)
    return nominal_loop(spec, design)


def _jacobian_one_row_at_a_time(loop, s0):
    """The reference: error_jacobian as it was, one loop evaluation per probe."""
    kin = loop.controller.kin
    beta = float(np.arctan2(kin.v_d, kin.u_d))
    kappa = float(loop.path.curvature(s0))
    xi0 = np.array([0.0, 0.0, -beta, kin.u_d, kin.v_d, kappa * np.hypot(kin.u_d, kin.v_d)])
    flow = error_flow(loop, s0)

    def f(xi, w):
        return flow(xi[None], w[None])[0]

    h = np.array([1e-2, 1e-2, 1e-5, 1e-4, 1e-4, 1e-6])
    w0 = np.zeros(5)
    A = np.column_stack([(f(xi0 + hk * e, w0) - f(xi0 - hk * e, w0)) / (2 * hk)
                         for hk, e in zip(h, np.eye(6))])
    B = np.column_stack([(f(xi0, 1e-4 * e) - f(xi0, -1e-4 * e)) / 2e-4 for e in np.eye(5)])
    return A, B, xi0


@pytest.mark.parametrize("s0", [0.0, 13.7, 250.3, 1234.56789])
def test_jacobian_in_one_batch_is_the_one_row_jacobian_bitwise(circle_design, s0):
    """error_jacobian evaluates its 22 probes as rows of one batch: the same numbers as one
    evaluation per probe (every row is computed on its own: no allocation, no BLAS product
    across rows), to the last bit."""
    loop = _circle_nominal_loop(circle_design)  # the loop linear_ultimate_bound linearizes
    A, B, xi0 = error_jacobian(loop, s0)
    A_ref, B_ref, xi0_ref = _jacobian_one_row_at_a_time(loop, s0)
    assert np.array_equal(A, A_ref) and np.array_equal(B, B_ref)
    assert np.array_equal(xi0, xi0_ref)
    # and it is a Jacobian: a one-sided difference of the flow agrees to first order
    e = np.eye(6)[1] * 1e-3
    fd = (error_flow(loop, s0)(xi0 + e, np.zeros((1, 5)))[0]
          - error_flow(loop, s0)(xi0, np.zeros((1, 5)))[0]) / 1e-3
    assert np.allclose(A[:, 1], fd, rtol=1e-2, atol=1e-6)


def test_peak_gains_of_a_mimo_system_against_direct_quadrature():
    """Per-group L1 gains of a 3-state system with 3 inputs (groups [0], [1, 2]) against
    the trapezoid rule on exp(A t) evaluated at every time on its own, and the cached
    A-only part reused for another B gives that B's gains."""
    from scipy.linalg import expm

    from pfctl.verify.linear_bound import peak_gains

    A = np.array([[-0.3, 1.0, 0.0], [-0.5, -0.4, 0.2], [0.0, 0.1, -1.0]])
    B1 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.5], [0.0, 0.3, 1.0]])
    B2 = np.eye(3)
    ts = np.linspace(0.0, 30.0 / 0.3, 40001)  # a longer horizon than peak_gains' own
    for B, groups in ((B1, [[0], [1, 2]]), (B2, [[0], [1], [2]]), (B1, [[0], [1, 2]])):
        g = peak_gains(A, B, groups, row=1)
        h = np.array([expm(A * t)[1] @ B for t in ts])
        a = np.column_stack([np.linalg.norm(h[:, gr], axis=1) for gr in groups])
        ref = np.trapezoid(a, ts, axis=0)
        assert g == pytest.approx(ref, rel=2e-4)


def _old_transient(A, delta0, duration):
    """The reference: the tail bound's transient as it was computed per run (powers of
    E applied to delta(t0) one block at a time)."""
    from scipy.linalg import expm

    n, m = 2000, 50
    E = expm(A * (duration / n))
    Ek = np.empty((m, 6))
    Ek[0] = delta0
    for k in range(1, m):
        Ek[k] = E @ Ek[k - 1]
    Em = np.linalg.matrix_power(E, m)
    y = np.empty((n // m + 1, 6))
    y[0] = np.eye(6)[1]
    for b in range(1, len(y)):
        y[b] = y[b - 1] @ Em
    return float(max(np.abs(y[:-1] @ Ek.T).max(), abs(y[-1] @ delta0)))


def test_one_linearization_per_path_segment(circle_design):
    """path_jacobian: error_jacobian at the middle of the path's first segment of that
    curvature, bitwise, whatever run asks (two start points, the same A), computed once
    per loop; at the run's own point the Jacobian differs only at round-off, and the
    first-order gains by the quadrature's sensitivity to it (< 1e-4), not more."""
    from pfctl.verify.linear_bound import linearization_point, path_jacobian, peak_gains

    loop = _circle_nominal_loop(circle_design)
    kap = float(np.round(loop.path.k[0], 12))
    s_mid = linearization_point(loop.path, kap, 13.7)
    assert s_mid == pytest.approx(0.5 * loop.path.length, rel=1e-15)
    A, B, xi0 = path_jacobian(loop, kap, 13.7)
    A2, B2, _ = path_jacobian(loop, kap, 1234.5)
    assert A2 is A and B2 is B  # remembered
    A_ref, B_ref, xi0_ref = error_jacobian(loop, s_mid)
    assert np.array_equal(A, A_ref) and np.array_equal(B, B_ref)
    assert np.array_equal(xi0, xi0_ref)
    assert linearization_point(loop.path, kap + 1.0, 13.7) == 13.7  # no such segment
    groups = [[0], [1], [2], [3, 4]]
    for s_run in (13.7, 1234.5):
        A_run, B_run, _ = error_jacobian(loop, s_run)
        assert np.abs(A_run - A).max() <= 1e-8 * np.abs(A).max()
        g_run, g = peak_gains(A_run, B_run, groups), peak_gains(A, B, groups)
        assert np.all(np.abs(g_run / g - 1) < 1e-4)


def test_linearization_point_on_lines_and_arcs():
    """On a path of lines and arcs each curvature is linearized in its first segment."""
    from pfctl.paths import Path

    p = Path(s0=np.array([0.0, 100.0, 150.0, 250.0]), seg_len=np.array([100.0, 50.0,
             100.0, 50.0]), x0=np.zeros(4), y0=np.zeros(4), h0=np.zeros(4),
             k=np.array([0.0, 0.02, 0.0, 0.02]), closed=False)
    from pfctl.verify.linear_bound import linearization_point

    assert linearization_point(p, 0.0, 170.0) == 50.0
    assert linearization_point(p, 0.02, 260.0) == 125.0
    assert p.curvature(125.0) == 0.02 and p.curvature(50.0) == 0.0
    # an arc so short that its middle rounds onto the next line's start (review): the
    # run's own point, never the line's curvature under the arc's key
    short = 1.5e-14
    q = Path(s0=np.array([0.0, 100.0, 100.0 + short]), seg_len=np.array([100.0, short, 100.0]),
             x0=np.zeros(3), y0=np.zeros(3), h0=np.zeros(3), k=np.array([0.0, 0.03, 0.0]),
             closed=False)
    assert q.curvature(100.0 + 0.5 * short) == 0.0  # the rounding this guards against
    assert linearization_point(q, 0.03, 150.0) == 150.0


def test_transient_rows_give_the_sequential_transient(circle_design):
    """The cached rows e_y1^T E^i give the transient of the per-run computation they
    replace to round-off, on random tail starts; a wrong row (a mutation) is seen."""
    from pfctl.verify.linear_bound import TRANSIENT_TIMES, _transient_rows, path_jacobian

    loop = _circle_nominal_loop(circle_design)
    A = path_jacobian(loop, float(np.round(loop.path.k[0], 12)), 0.0)[0]
    rng = np.random.default_rng(7)
    for duration in (100.0, 137.25):
        R = _transient_rows(A.tobytes(), 6, duration / TRANSIENT_TIMES)
        assert R.shape == (TRANSIENT_TIMES + 1, 6)
        for _ in range(5):
            delta0 = rng.normal(size=6) * np.array([5.0, 5.0, 0.05, 0.1, 0.1, 0.01])
            ref = _old_transient(A, delta0, duration)
            assert float(np.abs(R @ delta0).max()) == pytest.approx(ref, rel=1e-12)
        other = _transient_rows(A.tobytes(), 6, duration / TRANSIENT_TIMES, row=0)
        assert not np.allclose(other, R)


def test_cached_gains_are_not_shared_mutable():
    """peak_gains hands out a copy of its remembered gains: editing it changes nothing."""
    from pfctl.verify.linear_bound import peak_gains

    A = np.array([[-0.3, 1.0], [-0.5, -0.4]])
    B = np.eye(2)
    g = peak_gains(A, B, [[0], [1]])
    ref = g.copy()
    g[:] = 0.0
    assert np.array_equal(peak_gains(A, B, [[0], [1]]), ref)
