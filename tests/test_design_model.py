"""The design model is the vessel: D(p) = D0 + p D1 is the full linearization of the
Coriolis and centripetal terms (docs/theory.md sec. 2.1, 2.2, 6.5).

Independent references written out here: Fossen's ``m2c`` (MSS / PythonVehicleSimulator
``gnc.m2c``, 3-DOF branch) for ``C(nu)``, and the truth plant's own ``coriolis``.
"""


import numpy as np
import pytest

from pfctl import vessel
from pfctl.io import hdf5

from conftest import run_edited_config as _run


def m2c_3dof(M, nu):
    """Fossen's ``m2c(M, nu)`` for 3-DOF (surge, sway, yaw), written out from the published
    form: ``C = [[0, 0, -M22 v - M23 r], [0, 0, M11 u], [M22 v + M23 r, -M11 u, 0]]``."""
    M = 0.5 * (M + M.T)
    u, v, r = nu
    C = np.zeros((3, 3))
    C[0, 2] = -M[1, 1] * v - M[1, 2] * r
    C[1, 2] = M[0, 0] * u
    C[2, 0] = -C[0, 2]
    C[2, 1] = -C[1, 2]
    return C


def jacobian(fun, x, h):
    """Central-difference Jacobian, step ``h`` per coordinate."""
    J = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h[k]
        J[:, k] = (fun(x + e) - fun(x - e)) / (2 * h[k])
    return J


@pytest.mark.parametrize("p", [0.5, 2.0, 2.8])
def test_D1_is_the_linearized_coriolis_term(p):
    v = vessel.supply_vessel()
    tr = vessel.truth_plant(v, (1, 1, 1), (1, 1, 1), (0, 0))
    nu0 = np.array([p, 0.0, 0.0])
    h = np.array([1e-3, 1e-3, 1e-5])
    # C(nu) nu is quadratic: the central difference is exact up to round-off.
    J_m2c = jacobian(lambda nu: m2c_3dof(v.M, nu) @ nu, nu0, h)
    J_truth = jacobian(tr.coriolis, nu0, h)
    scale = np.abs(v.D1).max() * p
    np.testing.assert_allclose(p * v.D1, J_m2c, atol=1e-9 * scale)
    np.testing.assert_allclose(p * v.D1, J_truth, atol=1e-9 * scale)
    # The paper's D1 (rigid body only: m in D23, m x_g in D33) misses the added mass.
    D1_paper = np.zeros((3, 3))
    D1_paper[1, 2] = vessel.SUPPLY_MASS  # x_g = 0
    assert np.abs(p * D1_paper - J_m2c).max() > 0.1 * scale


def test_munk_moment_and_added_mass_entries():
    v = vessel.supply_vessel()
    m = vessel.SUPPLY_MASS
    a11, a22, a23 = v.M[0, 0] - m, v.M[1, 1] - m, v.M[1, 2]
    assert v.D1[1, 2] == pytest.approx(m + a11)
    assert v.D1[2, 1] == pytest.approx(a22 - a11)  # Munk moment per (u0 v)
    assert v.D1[2, 2] == pytest.approx(a23)
    assert np.all(v.D1[0] == 0) and v.D1[1, 1] == 0 and v.D1[:, 0].sum() == 0


def _max_real_eig(v, p):
    return float(np.linalg.eigvals(v.A(p)).real.max())


def test_open_loop_directionally_unstable_above_1p85():
    v = vessel.supply_vessel()
    # The numbers (+0.0030 at 2 m/s, +0.0205 at 2.8 m/s), computed again.
    assert _max_real_eig(v, 2.0) == pytest.approx(0.003016, abs=2e-6)
    assert _max_real_eig(v, 2.8) == pytest.approx(0.020484, abs=2e-6)
    from scipy.optimize import brentq

    p_crit = brentq(lambda p: _max_real_eig(v, p), 1.0, 2.5, xtol=1e-9)
    assert p_crit == pytest.approx(1.8531, abs=1e-3)
    # Closed form of the crossing: det(D(p)) = 0 (a real eigenvalue crosses zero), which
    # for the sway-yaw block is quadratic in p.
    Dsy = lambda p: v.D(p)[1:, 1:]  # noqa: E731
    c0 = np.linalg.det(Dsy(0.0))
    c1 = np.linalg.det(Dsy(1.0)) - np.linalg.det(Dsy(-1.0))
    c2 = 0.5 * (np.linalg.det(Dsy(1.0)) + np.linalg.det(Dsy(-1.0))) - c0
    roots = np.roots([c2, 0.5 * c1, c0])
    assert min(r for r in roots.real if r > 0) == pytest.approx(p_crit, rel=1e-6)
    # The paper's model (rigid-body D1 only) is stable there: the defect of issue 11.
    paper = vessel.Vessel(M=v.M, D0=v.D0, D1=np.array([[0, 0, 0], [0, 0, 6e6], [0, 0, 0.0]]),
                          B_u=v.B_u, tau_max=v.tau_max)
    assert _max_real_eig(paper, 2.8) < -0.01


def test_remainder_is_surge_row_only_when_scheduled_on_u():
    """``C(nu) nu - u D1 nu = [-(M22 v + M23 r) r, 0, 0]`` exactly (docs/theory.md sec. 6.5)."""
    v = vessel.supply_vessel()
    tr = vessel.truth_plant(v, (1, 1, 1), (1, 1, 1), (0, 0))
    rng = np.random.default_rng(11)
    for nu in rng.uniform([-1, -1, -0.05], [3, 1, 0.05], size=(200, 3)):
        rem = tr.coriolis(nu) - nu[0] * v.D1 @ nu
        expect = -(v.M[1, 1] * nu[1] + v.M[1, 2] * nu[2]) * nu[2]
        np.testing.assert_allclose(rem, [expect, 0, 0], atol=1e-8 * np.abs(v.M).max())


def test_design_file_records_the_full_linearization(config_design, tmp_path):
    spec, d = config_design("paper_circle")
    v = vessel.from_spec(spec.vessel)
    target = tmp_path / "design.h5"
    hdf5.write_design(target, d, "vessel: {model: supply}\n")
    back, _ = hdf5.read_design(target)
    p_ends = back.vertices[:, 0]
    np.testing.assert_allclose(back.D, v.D(p_ends), rtol=1e-12)
    np.testing.assert_allclose(back.D[:, 2, 1], p_ends * (v.M[1, 1] - v.M[0, 0])
                               + v.D0[2, 1], rtol=1e-12)
    # At p = 2 m/s the recorded model (interpolated between its vertices) is unstable,
    lam = (2.0 - p_ends[0]) / (p_ends[1] - p_ends[0])
    D2 = (1 - lam) * back.D[0] + lam * back.D[1]
    assert np.linalg.eigvals(-np.linalg.solve(back.M, D2)).real.max() > 0.0029
    # and C.2 holds on it for the shipped gains (exact decay at 201 points of the range).
    from pfctl.design.polytope import decay_certified, interpolate_W

    p = np.linspace(p_ends[0], p_ends[1], 201)
    F = v.A(p) + v.B @ interpolate_W(back.W_ends(), p, p_ends[0], p_ends[1]) @ back.P
    assert decay_certified(F, back.P).min() >= float(back.attrs["alpha"]) - 1e-6


def test_time_constant_default_and_off(make_spec, circle_spec_dict):
    assert np.all(vessel.supply_vessel().thrusters.time_constant == 1.0)
    circle_spec_dict["vessel"] = {"model": "supply"}
    assert np.all(vessel.from_spec(make_spec(circle_spec_dict).vessel)
                  .thrusters.time_constant == 1.0)
    circle_spec_dict["vessel"] = {"model": "supply", "thruster_time_constant": 0.0}
    assert np.all(vessel.from_spec(make_spec(circle_spec_dict).vessel)
                  .thrusters.time_constant == 0.0)


# ------------------------------------------------------------ verify on the truth plant
def test_peak_gain_closed_forms():
    from pfctl.verify.lyapunov import peak_gains

    # First order: int |b e^{-a t}| = b/a.
    g = peak_gains(np.array([[-0.2]]), np.array([[3.0]]), [[0]], row=0)
    assert g[0] == pytest.approx(15.0, rel=1e-4)
    # Damped oscillator y'' + 2 z w y' + w^2 y = u: the L1 norm of its impulse response
    # exceeds the DC gain 1/w^2 (the response changes sign), computed here by quadrature.
    w, z = 0.5, 0.2
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    g = peak_gains(A, np.array([[0.0], [1.0]]), [[0]], row=0)
    wd = w * np.sqrt(1 - z * z)
    t = np.linspace(0, 400, 400001)
    h = np.exp(-z * w * t) * np.sin(wd * t) / wd
    assert g[0] == pytest.approx(np.trapezoid(np.abs(h), t), rel=1e-4)
    assert g[0] > 1 / w**2 * 1.2
    assert np.isinf(peak_gains(np.array([[0.01]]), np.array([[1.0]]), [[0]], row=0)[0])


def _tail_max_y1(run):
    import h5py

    with h5py.File(run / "sim.h5") as f:
        t, y1 = f["sim"]["t"][:], np.abs(f["sim"]["errors"][:, 1])
    return float(y1[t >= 300].max())


@pytest.mark.slow
def test_first_order_bound_is_tight_under_parameter_errors(tmp_path):
    """S5 of docs/theory.md sec. 6.5a: +20 % inertia, -20 % damping, no current."""
    def edit(d):
        d["simulation"].update(rtol=1e-8, atol=1e-10, plant={
            "model": "truth", "M_scale": [1.2, 1.2, 1.2], "D_scale": [0.8, 0.8, 0.8]})
    checks, report, run = _run(tmp_path, "paper_circle", edit)
    chk = checks["V1 along trajectory"]
    assert chk.status == "bounded"
    observed = _tail_max_y1(run)
    lin = chk.detail["y1_linear_bound"]
    assert observed <= lin <= 3 * observed
    # The sound level is valid and far looser (sec. 6.5a: the conservatism).
    assert chk.detail["y1_ultimate_bound"] > 10 * lin


@pytest.mark.slow
def test_truth_plant_at_nominal_parameters(tmp_path):
    def truth(d):
        d["simulation"]["plant"] = {"model": "truth"}
    checks, _, _ = _run(tmp_path, "straight_line", truth)
    chk = checks["V1 along trajectory"]
    assert chk.status == "pass" and "remainder vanishes" in chk.summary
    # On the circle the remainder is a constant force on the path: bounded, small.
    checks, _, run = _run(tmp_path, "paper_circle", truth)
    chk = checks["V1 along trajectory"]
    assert chk.status == "bounded"
    assert chk.detail["y1_linear_bound"] < 0.01
    assert chk.detail["y1_ultimate_bound"] < 1.0


@pytest.mark.slow
def test_thruster_lag_is_certified_locally(tmp_path):
    def lag(d):
        d["vessel"]["thruster_time_constant"] = 1.0
    checks, report, _ = _run(tmp_path, "paper_circle", lag)
    assert checks["thruster lag certificate"].status == "pass"  # tests/test_lag.py
    assert checks["V1 along trajectory"].status == "bounded"
    assert checks["V1 along trajectory"].detail["thrust_lag"] is True
    assert checks["performance"].detail["final_abs_y1"] < 0.01  # it still captures
    assert report["overall"] == "bounded"
