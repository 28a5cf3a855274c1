"""Uncertain inertia: the descriptor form of C.2 and C.3 (docs/theory.md sec. 5.8).

With ``q`` in ``M`` the closed loop ``M(q)^-1 (-D + B_u K)`` is not affine in ``q``; the
design works on ``M z' = (-D + B_u K) z`` instead. What is checked here, each against
something the design code does not compute itself: the corners of the descriptor LMI
certify random interior points (exact eigenvalues); for a known inertia the descriptor
form loses nothing against the standard one; ``max_decay`` is tight; a broken
certificate is refused; and a plain corner check is shown not to be a certificate.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pfctl import vessel as vessel_mod
from pfctl.design import lmi
from pfctl.design.polytope import (
    c3_margin,
    decay_certified,
    descriptor_c3_matrix,
    interpolate_W,
    polytope,
)
from pfctl.design.synthesis import recheck_c2, synthesize
from pfctl.errors import InfeasibleError, SpecError
from pfctl.io import hdf5
from pfctl.io.yamlspec import load_spec, spec_from_mapping
from pfctl.verify import verify_run
from pfctl.verify.lmi_grid import check_c2, check_c3, check_descriptor, parameter_grid

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "uncertain_inertia.yaml"


@pytest.fixture(scope="module")
def uncertain(config_design):
    """The session's design of the config (test_export and test_kernel solve it too)."""
    spec, d = config_design("uncertain_inertia")
    return spec, load_spec(CONFIG)[1], d


def _box_samples(ves, p_range, n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([p_range[0]] + [a for a, _ in ves.q_range])
    hi = np.array([p_range[1]] + [b for _, b in ves.q_range])
    return lo + (hi - lo) * rng.random((n, lo.size))


def test_config_uses_descriptor_form(uncertain):
    spec, _, d = uncertain
    ves = vessel_mod.from_spec(spec.vessel)
    assert ves.inertia_uncertain
    assert d.attrs["c2_form"] == "descriptor"
    assert d.vertices.shape == (16, 4)  # p and three scalars: 2^4 corners
    # M at the corners is the spec's M plus q M_coef, and A = -M^-1 D there.
    np.testing.assert_allclose(d.M_vertices, ves.M_at(d.vertices))
    np.testing.assert_allclose(d.A, -np.linalg.solve(d.M_vertices, d.D), rtol=1e-12)
    # The gain depends on the measured p only.
    p = d.vertices[:, 0]
    for pv in np.unique(p):
        np.testing.assert_allclose(d.W[p == pv], np.broadcast_to(d.W[p == pv][0],
                                                                 d.W[p == pv].shape))


def test_corners_certify_random_interior_points(uncertain):
    """The theorem of sec. 5.8: descriptor LMIs at the corners imply, at every point of
    the box, ``F^T P + P F <= -2 alpha P`` and C.3, for the exact ``F = M(q)^-1 G``."""
    spec, _, d = uncertain
    ves = vessel_mod.from_spec(spec.vessel)
    th = _box_samples(ves, d.p_range, 4000)
    K = interpolate_W(d.W_ends(), th[:, 0], *d.p_range) @ d.P
    F = -np.linalg.solve(ves.M_at(th), ves.D_at(th) - d.B_u @ K)
    alpha = d.attrs["alpha"]
    assert decay_certified(F, d.P).min() >= alpha - 1e-6
    at = d.attrs
    assert c3_margin(d.Kz, d.P, F, at["b1"], at["b2"], at["b3"], at["mu"]).min() > 0


def test_verify_grid_has_interior_q_and_passes(uncertain):
    spec, _, d = uncertain
    ves = vessel_mod.from_spec(spec.vessel)
    grid = parameter_grid(d, 101, ves.q_range, spec.verify.q_points)
    q = grid[:, 1]
    assert len(np.unique(q)) == spec.verify.q_points
    assert check_c2(d, ves.A_at, grid, ves.B_at).status == "pass"
    assert check_c3(d, ves.A_at, grid, ves.B_at).status == "pass"
    # The grid must use B(q) = M(q)^-1 B_u: with the nominal B the check measures a
    # different closed loop (a mutation that must change the answer).
    wrong = check_c2(d, ves.A_at, grid)
    assert abs(wrong.margin - check_c2(d, ves.A_at, grid, ves.B_at).margin) > 1e-4


def test_descriptor_form_is_lossless_for_known_inertia(make_spec, circle_spec_dict):
    """Same alpha* from both forms when M is known: Finsler's lemma is exact at one point,
    and sharing the slack between corners costs nothing measurable here."""
    spec = make_spec(circle_spec_dict)
    poly, E_s, D_s, box, f = _scaled_problem(
        spec, (spec.design.parameter.min, spec.design.parameter.max))
    A_s, B_s = poly.scaled()

    def best(solve):
        lo, hi = 0.0, 0.5
        while hi - lo > 2e-4:
            mid = 0.5 * (lo + hi)
            r = solve(mid)
            try:
                ok = r.Y is not None and recheck_c2(
                    poly, r.W, r.Y, mid, f, box, r.X3, r.X4) is not None
            except InfeasibleError:
                ok = False
            lo, hi = (mid, hi) if ok else (lo, mid)
        return lo

    a_std = best(lambda a: lmi.solve_c2(A_s, B_s, poly.p_index, a, box, f))
    a_des = best(lambda a: lmi.solve_c2_descriptor(E_s, D_s, poly.p_index, a, box, f))
    assert a_std > 0.05
    assert abs(a_std - a_des) < 1e-3


def _scaled_problem(spec, p_range):
    """``(poly, E_s, D_s, box, f)``: the scaled descriptor data of a spec's design box."""
    poly = polytope(vessel_mod.from_spec(spec.vessel), *p_range)
    E_s, D_s = poly.scaled_descriptor()
    box = lmi.box_corners(spec.design.input_bound.velocity_error) @ np.linalg.inv(poly.S).T
    return poly, E_s, D_s, box, spec.design.input_bound.fraction


def test_max_decay_is_tight_in_descriptor_form(uncertain):
    spec, _, d = uncertain
    poly, E_s, D_s, box, f = _scaled_problem(spec, d.p_range)
    alpha = d.attrs["alpha"]
    ok = lmi.solve_c2_descriptor(E_s, D_s, poly.p_index, alpha, box, f)
    assert ok.Y is not None
    recheck_c2(poly, ok.W, ok.Y, alpha, f, box, ok.X3, ok.X4)
    worse = lmi.solve_c2_descriptor(E_s, D_s, poly.p_index, alpha + 1e-3, box, f)
    if worse.Y is not None:
        with pytest.raises(InfeasibleError):
            recheck_c2(poly, worse.W, worse.Y, alpha + 1e-3, f, box, worse.X3, worse.X4)


def test_recheck_refuses_a_broken_descriptor_certificate(uncertain):
    spec, _, d = uncertain
    poly, E_s, D_s, box, f = _scaled_problem(spec, d.p_range)
    r = lmi.solve_c2_descriptor(E_s, D_s, poly.p_index, 0.05, box, f)
    recheck_c2(poly, r.W, r.Y, 0.05, f, box, r.X3, r.X4)
    with pytest.raises(InfeasibleError, match="descriptor C.2"):
        recheck_c2(poly, r.W, r.Y, 0.05, f, box, -r.X3, r.X4)  # slack sign flipped
    # Without the slack only the corners are rechecked, and they pass: it is the
    # descriptor LMI's recheck that refuses the bad slack (and covers the interior).
    recheck_c2(poly, r.W, r.Y, 0.05, f, box)


def test_corner_checks_are_not_a_certificate():
    """Why the descriptor form (and interior grid points): with one scalar in both M and D,
    the exact decay of ``F(q) = M(q)^-1 G(q)`` is worst inside the interval, not at its
    ends (fixed gains; P = I). A closed-form example, independent of the design code."""
    M0 = np.array([[0.82407834, -0.25416859], [-0.25416859, 1.82742301]])
    Mc = np.array([[0.47513007, -0.16915155], [-0.16915155, -1.51456323]])
    G0 = np.array([[-1.36924994, 1.14796095], [0.30548421, -0.96311963]])
    Gc = np.array([[-0.77035819, 1.06535901], [-0.48497132, -0.43127536]])
    q = np.linspace(-1, 1, 201)
    M = M0 + q[:, None, None] * Mc
    assert np.linalg.eigvalsh(M).min() > 0
    F = np.linalg.solve(M, G0 + q[:, None, None] * Gc)
    a = decay_certified(F, np.eye(2))
    ends = min(a[0], a[-1])
    assert ends > 0
    assert a.min() < 0.5 * ends  # the interior is more than twice as slow
    assert -0.9 < q[np.argmin(a)] < 0.9


def test_c3_descriptor_certificate_is_rechecked(uncertain):
    spec, _, d = uncertain
    cert = d.certificate
    assert cert["descriptor_Lambda"].shape == (9, 3)
    assert d.attrs["descriptor_c3_margin"] > 0
    ves = vessel_mod.from_spec(spec.vessel)
    poly = polytope(ves, *d.p_range)
    S = poly.S
    R = np.linalg.inv(poly.B_u @ poly.N)
    at = d.attrs
    a = at["c3_scale_a"]
    Kt = a**2 * S @ d.Kz @ S
    G = -poly.D + poly.B_u @ d.K

    def smallest(Kt_, Lam):
        return min(np.linalg.eigvalsh(descriptor_c3_matrix(
            Kt_, Lam, R @ Mj @ S, R @ Gj @ S, S @ d.P @ S, S @ S, a, at["b1"], at["b2"],
            at["b3"], at["mu"]))[0] for Mj, Gj in zip(poly.M, G))

    assert smallest(Kt, cert["descriptor_Lambda"]) > 0
    assert smallest(0.5 * Kt, cert["descriptor_Lambda"]) < 0  # half the Kz: not enough
    assert smallest(Kt, 0 * cert["descriptor_Lambda"]) < 0  # no multiplier: no proof


def test_design_file_round_trip(uncertain, tmp_path):
    spec, text, d = uncertain
    target = tmp_path / "design.h5"
    hdf5.write_design(target, d, text)
    back, _ = hdf5.read_design(target)
    np.testing.assert_array_equal(back.M_vertices, d.M_vertices)
    for k, v in d.certificate.items():
        np.testing.assert_array_equal(back.certificate[k], v)
    assert back.attrs["c2_form"] == "descriptor"


@pytest.mark.parametrize("edit, key, expected", [
    (lambda u: u.update(M_coef=[[0, 1e5, 0], [0, 0, 0], [0, 0, 0]]),
     "vessel.uncertainty[0]", "M_coef must be symmetric"),
    (lambda u: (u.pop("D_coef"), u.pop("M_coef", None)),
     "vessel.uncertainty[0]", "give D_coef, M_coef or both"),
    (lambda u: u.update(M_coef=[[-7e6, 0, 0], [0, 0, 0], [0, 0, 0]], min=0.0, max=1.5),
     "vessel.uncertainty", "M(q) is not positive definite at the corner q = (1.5)"),
])
def test_bad_inertia_uncertainty_is_refused(make_spec, circle_spec_dict, edit, key,
                                            expected):
    d = circle_spec_dict
    unc = {"name": "q", "D_coef": [[0, 0, 0], [0, 0, 0], [0, 0, 1e7]], "min": -0.1,
           "max": 0.1}
    edit(unc)
    d["vessel"]["uncertainty"] = [unc]
    with pytest.raises(SpecError) as err:
        make_spec(d)
    assert err.value.path == key
    assert expected in err.value.message


@pytest.mark.slow  # end to end: design, simulate, verify (~8 s)
def test_cli_end_to_end(cli, tmp_path):
    run = tmp_path / "run"
    r = cli("design", CONFIG, "--out", run)
    assert r.exit_code == 0, r.output
    assert "descriptor" in r.output
    r = cli("simulate", run, "--no-plot")
    assert r.exit_code == 0, r.output
    r = cli("verify", run)
    assert r.exit_code == 0, r.output
    assert "125125 points" in r.output  # 1001 p values x 5^3 q values
    assert "overall: pass" in r.output


def test_spec_M_is_the_value_at_q_zero(make_spec, circle_spec_dict):
    """``M(q) = M + q M_coef`` with the spec's (or the supply vessel's) M at q = 0; the
    controller uses ``M(nominal)``."""
    d = circle_spec_dict
    dM = np.diag([1e5, 2e5, 3e7])
    d["vessel"]["uncertainty"] = [{"name": "q", "M_coef": dM.tolist(), "min": 0.0,
                                   "max": 2.0, "nominal": 0.5}]
    ves = vessel_mod.from_spec(make_spec(d).vessel)
    base = vessel_mod.supply_vessel().M
    np.testing.assert_allclose(ves.M, base + 0.5 * dM)
    np.testing.assert_allclose(ves.M_at(np.array([[1.0, 2.0]]))[0], base + 2.0 * dM)
    np.testing.assert_allclose(ves.B_at(np.array([[1.0, 0.0]]))[0], np.linalg.inv(base))


# A custom vessel with one scalar in both M and D (found by a random search in review):
# the standard-form design, certified exactly at the two corners, is unstable inside.
T35 = {"M": [[6.6525, 3.5042, 1.3756], [3.5042, 3.0086, 0.2031], [1.3756, 0.2031, 2.2775]],
       "M_coef": [[-1.0264, -0.4086, 1.1562], [-0.4086, 0.0665, 1.5141],
                  [1.1562, 1.5141, -0.2172]],
       "D0": [[1.202, 1.1434, 0.6537], [-0.0515, 1.5347, -1.7477], [0.1559, -0.6917, 1.8681]],
       "D_coef": [[0.671, 0.82, 0.719], [2.2551, 1.1651, -0.7461],
                  [-0.8183, 2.3282, -0.6633]]}


def _t35_spec(make_spec, circle_spec_dict, B_u=None):
    d = circle_spec_dict
    d["vessel"] = {"model": "custom", "M": T35["M"], "D0": T35["D0"],
                   "D1": [[0.0] * 3] * 3, "tau_max": [3.0, 3.0, 3.0],
                   "uncertainty": [{"name": "q", "M_coef": T35["M_coef"],
                                    "D_coef": T35["D_coef"], "min": -1.0, "max": 1.0,
                                    "nominal": 0.0}]}
    if B_u is not None:
        d["vessel"]["B_u"] = B_u
    d["design"]["input_bound"] = {"fraction": 0.8, "velocity_error": [0.5, 0.5, 0.5]}
    return make_spec(d)


def _interior_decay(ves, P, W_ends, p_range):
    th = np.array([(p, q) for p in np.linspace(*p_range, 11)
                   for q in np.linspace(*ves.q_range[0], 201)])
    K = interpolate_W(W_ends, th[:, 0], *p_range) @ P
    F = np.linalg.solve(ves.M_at(th), -ves.D_at(th) + ves.B_u @ K)
    return decay_certified(F, P).min()


@pytest.mark.slow  # a second full descriptor design and an interior scan (~4 s)
def test_standard_form_fails_inside_where_descriptor_form_holds(make_spec, circle_spec_dict):
    spec = _t35_spec(make_spec, circle_spec_dict)
    ves = vessel_mod.from_spec(spec.vessel)
    d = synthesize(spec)
    assert d.attrs["c2_form"] == "descriptor"
    assert _interior_decay(ves, d.P, d.W_ends(), d.p_range) >= d.attrs["alpha"] - 1e-6
    # The standard form on the corner matrices, with the exact corner recheck, at the
    # decay the descriptor design reached: certified at the corners, unstable inside.
    poly = polytope(ves, *d.p_range)
    A_s, B_s = poly.scaled()
    box = lmi.box_corners(spec.design.input_bound.velocity_error) @ np.linalg.inv(poly.S).T
    alpha = d.attrs["alpha"]
    r = lmi.solve_c2(A_s, B_s, poly.p_index, alpha, box, spec.design.input_bound.fraction)
    chk = recheck_c2(poly, r.W, r.Y, alpha, spec.design.input_bound.fraction, box)
    W_ends = poly.N @ r.W @ poly.S
    assert decay_certified(chk["F"], chk["P"]).min() >= alpha - 1e-6  # corners: fine
    assert _interior_decay(ves, chk["P"], W_ends, d.p_range) < 0  # inside: unstable
    # verify's grid (interior q) sees it too.
    bad = replace(d, W=chk["W"], K=chk["K"], P=chk["P"])
    grid = parameter_grid(bad, 11, ves.q_range, 21)
    assert check_c2(bad, ves.A_at, grid, ves.B_at).status == "fail"


@pytest.mark.slow  # a third full descriptor design (~3 s)
def test_input_matrix_other_than_identity(make_spec, circle_spec_dict):
    """``R = (B_u N)^-1`` in the scaled descriptor data: with ``B_u = I`` a slip to
    ``N^-1`` would go unnoticed."""
    B_u = [[1.0, 0.3, 0.0], [0.0, 0.8, 0.2], [0.1, 0.0, 1.2]]
    spec = _t35_spec(make_spec, circle_spec_dict, B_u=B_u)
    ves = vessel_mod.from_spec(spec.vessel)
    d = synthesize(spec)
    assert _interior_decay(ves, d.P, d.W_ends(), d.p_range) >= d.attrs["alpha"] - 1e-6
    assert check_descriptor(d).status == "pass"


def test_verify_run_uses_the_uncertain_input_matrix(uncertain):
    spec, _, d = uncertain
    ves = vessel_mod.from_spec(spec.vessel)
    by = {c.name: c for c in verify_run(spec, d)}
    grid = parameter_grid(d, spec.verify.grid_points, ves.q_range, spec.verify.q_points)
    right = check_c2(d, ves.A_at, grid, ves.B_at)
    assert by["C.2 vertex LMI on grid"].margin == pytest.approx(right.margin, rel=1e-12)
    assert by["descriptor certificate"].status == "pass"


def test_verify_refuses_a_tampered_descriptor_certificate(uncertain, tmp_path, edit_h5,
                                                          cli):
    spec, text, d = uncertain
    run = tmp_path / "run"
    run.mkdir()
    hdf5.write_design(run / "design.h5", d, text)
    with edit_h5(run / "design.h5") as f:
        f["design/descriptor_X3"][...] = -f["design/descriptor_X3"][...]
    back, _ = hdf5.read_design(run / "design.h5")
    chk = check_descriptor(back)
    assert chk.status == "fail" and chk.margin < 0
    r = cli("verify", run)
    assert r.exit_code == 1, r.output
    assert "descriptor certificate" in r.output


def test_truth_plant_at_a_corner_of_the_box(uncertain):
    """``simulation.plant.q`` puts the truth plant anywhere in the box: its M and D0 are
    the model's at that q; the kernel integrates it as the reference does."""
    spec, _, d = uncertain
    from pfctl.kernel import make_rhs
    from pfctl.simulate import build_loop

    q = (0.3, 0.2, -0.2)
    data = spec.model_dump()
    data["simulation"]["plant"] = {"model": "truth", "q": list(q)}
    s = spec_from_mapping(data)
    ves = vessel_mod.from_spec(s.vessel)
    loop = build_loop(s, d)
    theta = np.array([[0.0, *q]])
    np.testing.assert_allclose(loop.truth.M, ves.M_at(theta)[0], rtol=1e-14)
    np.testing.assert_allclose(loop.truth.D, ves.D_at(theta)[0], rtol=1e-14)
    assert not np.allclose(loop.truth.M, ves.M)
    rhs = make_rhs(loop)
    rng = np.random.default_rng(3)
    for _ in range(20):
        X = loop.initial_state(np.array([rng.uniform(-500, 500), rng.uniform(-500, 500),
                                         rng.uniform(-3, 3)]),
                               np.array([rng.uniform(0.5, 2.8), rng.uniform(-0.3, 0.3),
                                         rng.uniform(-0.02, 0.02)]))
        ref = loop.rhs(0.0, X)
        np.testing.assert_allclose(rhs(0.0, X), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("plant, key, expected", [
    ({"model": "nominal", "q": [0.0, 0.0, 0.0]}, "simulation.plant", "set model: truth"),
    ({"model": "truth", "q": [0.0, 0.0]}, "", "expected one per vessel.uncertainty scalar"),
    ({"model": "truth", "q": [-10.0, 0.0, 0.0]}, "simulation.plant.q",
     "M(q) is not positive definite"),
])
def test_bad_plant_q_is_refused(uncertain, plant, key, expected):
    spec, _, _ = uncertain
    data = spec.model_dump()
    data["simulation"]["plant"] = plant
    with pytest.raises(SpecError) as err:
        spec_from_mapping(data)
    assert err.value.path == key
    assert expected in err.value.message


def test_descriptor_margin_slope_is_the_finite_difference(uncertain):
    """The slope of the descriptor margin (picos duals of the 6x6 vertex LMIs, with
    ``d/dalpha`` of their ``alpha E_j Y`` block) against a finite difference of ``s``;
    and the Newton search took fewer solves than regula falsi did (10)."""
    spec, _, d = uncertain
    poly, E_s, D_s, box, f = _scaled_problem(spec, d.p_range)
    h = 1e-5
    for a in (0.05, d.attrs["alpha"]):
        r = lmi.c2_margin(None, None, poly.p_index, a, box, f, E_s, D_s)
        up = lmi.c2_margin(None, None, poly.p_index, a + h, box, f, E_s, D_s).s
        dn = lmi.c2_margin(None, None, poly.p_index, a - h, box, f, E_s, D_s).s
        assert r.slope is not None and r.slope < 0
        assert r.slope == pytest.approx((up - dn) / (2 * h), rel=1e-4)
    assert d.attrs["solves"] < 10
