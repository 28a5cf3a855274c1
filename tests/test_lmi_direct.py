"""The direct CVXOPT forms (pfctl/design/lmi_direct.py, sdp.py) against the picos
reference formulations of pfctl/design/lmi.py, on the shipped standard-form configs;
mutated direct forms must fail the same comparison; the CVXOPT-failure handling."""

import numpy as np
import pytest

from pfctl.design import lag, lmi, lmi_direct, sdp
from pfctl.design.polytope import polytope
from pfctl.design.sdp import Program, block

STANDARD = ["paper_circle", "paper_literal", "straight_line", "lawnmower", "paper_circle_10hz",
            "current_circle"]
"""The shipped configs in standard form (uncertain_inertia: descriptor form, on picos)."""
TOL = 1e-7
"""Agreement asked of two solves of the same problem [-]: CVXOPT's tolerances are 1e-8
(relative), so the optimal values agree to ~1e-8 of their scale (they are bitwise equal
today: the direct form hands CVXOPT picos's own cone data)."""


def _c2_data(spec):
    from pfctl.build import build

    d = spec.design
    poly = polytope(build(spec).vessel, d.parameter.min, d.parameter.max)
    A_s, B_s = poly.scaled()
    box_s = lmi.box_corners(d.input_bound.velocity_error) @ np.linalg.inv(poly.S).T
    return A_s, B_s, poly.p_index, box_s, d.input_bound.fraction


def _margins(fn, data, alphas):
    A_s, B_s, p, box_s, f = data
    return np.array([fn(A_s, B_s, p, a, box_s, f).s for a in alphas])


@pytest.mark.parametrize("name", STANDARD)
def test_c2_margin_and_solution_agree_with_picos(name, config_design):
    spec, design = config_design(name)
    data = _c2_data(spec)
    alpha = design.attrs["alpha"]
    alphas = [0.0, 0.5 * alpha, alpha, alpha + 1e-3, spec.design.max_decay_upper]
    ref, new = _margins(lmi.c2_margin, data, alphas), _margins(lmi_direct.c2_margin, data, alphas)
    np.testing.assert_allclose(new, ref, rtol=0, atol=TOL * max(1.0, np.abs(ref).max()))
    A_s, B_s, p, box_s, f = data
    for bound in (f, None):  # the final feasibility solve, and the min-bound form
        r0 = lmi.solve_c2(A_s, B_s, p, alpha, box_s, bound, spec.design.margin)
        r1 = lmi_direct.solve_c2(A_s, B_s, p, alpha, box_s, bound, spec.design.margin)
        assert r1.status == r0.status
        assert np.trace(r1.Y) == pytest.approx(np.trace(r0.Y), rel=TOL)
        assert r1.bound == pytest.approx(r0.bound, rel=TOL)
        # the solution itself, not only the objective: a gain W given to the wrong
        # vertices leaves the optimal values alone and moves W (review mutation)
        _same_arrays(r1.Y, r0.Y)
        _same_arrays(r1.W, r0.W)


def _same_arrays(got, ref):
    """The direct form's solution against picos's, to :data:`TOL` of its scale."""
    assert got is not None and ref is not None and np.shape(got) == np.shape(ref)
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("name", STANDARD)
def test_c3_and_common_lyapunov_agree_with_picos(name, config_design):
    from pfctl.build import build
    from pfctl.guidance import c1_constants

    spec, design = config_design(name)
    model = build(spec)
    d = spec.design
    kc = c1_constants(model.guidance, model.path.max_curvature, d.R_y, d.R_s)
    PF = design.P @ (design.A + design.B_vertices @ design.K)
    k0 = lmi.solve_c3(PF, kc.b1, kc.b2, kc.b3, d.mu, d.margin)
    k1 = lmi_direct.solve_c3(PF, kc.b1, kc.b2, kc.b3, d.mu, d.margin)
    assert k1.status == k0.status
    assert np.trace(k1.Kz) == pytest.approx(np.trace(k0.Kz), rel=TOL)
    _same_arrays(k1.Kz, k0.Kz)
    if model.vessel.thrusters is None:
        return
    mo = lag.vertex_models(design, model.vessel)
    T = float(design.attrs["lag_T_max_velocity"])
    for t in (0.5 * T, T, 1.05 * T):
        A_list = lag.vertex_matrices(mo, t)
        s0 = lmi.common_lyapunov_margin(A_list, lag.LAG_DECAY)[1]
        s1 = lmi_direct.common_lyapunov_margin(A_list, lag.LAG_DECAY)[1]
        assert s1 == pytest.approx(s0, rel=0, abs=TOL * max(1.0, abs(s0)))
    st0, X0, _ = lmi.solve_common_lyapunov(lag.vertex_matrices(mo, 0.5 * T), lag.LAG_DECAY)
    st1, X1, _ = lmi_direct.solve_common_lyapunov(lag.vertex_matrices(mo, 0.5 * T),
                                                  lag.LAG_DECAY)
    assert st1 == st0 and X0 is not None and X1 is not None
    lam = np.linalg.eigvalsh
    assert lam(X1)[-1] == pytest.approx(lam(X0)[-1], rel=TOL)  # the objective t
    _same_arrays(X1, X0)


def _mutated_margin(A_s, B_s, p_index, alpha, box_s, bound):
    """c2_margin with one slip in the vertex LMI (``W^T B`` for ``W^T B^T``)."""
    prob = Program()
    W0 = prob.real(3, 3)
    Y = prob.symmetric(3)
    s = prob.real(1)
    W = [W0, prob.real(3, 3)]
    for j, Aj in enumerate(A_s):
        Bj = B_s[j] if np.ndim(B_s) == 3 else B_s
        Wi = W[int(p_index[j])]
        E = Aj @ Y + Y @ Aj.T + Bj @ Wi + Wi.T @ Bj + 2.0 * alpha * Y
        prob.psd(-E - s.times_eye(3))
    lmi_direct._box_and_bound(prob, Y, W, box_s, bound)
    status, _, x, _ = prob.solve(prob.objective(-1.0 * s))
    return lmi.MarginResult(status, float(s.value(x)[0, 0]) if x is not None else None, 0.0)


def _mutated_box_margin(A_s, B_s, p_index, alpha, box_s, bound):
    """c2_margin with the box constraint's corner halved (a slip in the ``c`` block)."""
    return lmi_direct.c2_margin(A_s, B_s, p_index, alpha, 0.5 * np.asarray(box_s), bound)


@pytest.mark.parametrize("mutant", [_mutated_margin, _mutated_box_margin])
def test_a_mutated_direct_form_fails_the_comparison(mutant, config_design):
    spec, design = config_design("paper_circle")
    data = _c2_data(spec)
    alphas = [0.0, design.attrs["alpha"]]
    ref, bad = _margins(lmi.c2_margin, data, alphas), _margins(mutant, data, alphas)
    assert np.abs(bad - ref).max() > 100 * TOL * max(1.0, np.abs(ref).max())


def _rank_deficient():
    """A problem with a variable that appears nowhere (``Rank([G; A]) < n``): CVXOPT's
    CHOL and LDL2 raise on it, a regularized LDL solves it."""
    prob = Program()
    Y = prob.symmetric(3)
    W = prob.real(3, 3)
    prob.real(1)  # unused
    prob.psd(Y - 0.1 * np.eye(3))
    prob.psd(block([[Y, W.T], [W, np.eye(3)]]))
    prob.psd(np.eye(3) - Y)
    return prob, Y


def test_direct_solver_crash_is_retried_once_then_reported():
    crash = {"cvxopt_kktsolver": "ldl2", "cvxopt_kktreg": 1e-9}
    prob, Y = _rank_deficient()
    status, msg, x, _ = prob.solve(prob.objective(Y.trace()), first=crash)
    assert status == lmi.SolveStatus.FEASIBLE and "retried with LDL after" in msg
    assert np.trace(Y.value(x)) == pytest.approx(0.3, abs=1e-6)
    saved = dict(lmi.RETRY_OPTIONS)
    try:  # a retry that crashes too: one line, status "solver failure", no exception
        lmi.RETRY_OPTIONS.clear()
        lmi.RETRY_OPTIONS.update(crash)
        status, msg, x, _ = prob.solve(prob.objective(Y.trace()), first=crash)
    finally:
        lmi.RETRY_OPTIONS.clear()
        lmi.RETRY_OPTIONS.update(saved)
    assert status == lmi.SolveStatus.FAILURE and x is None
    assert "\n" not in msg and "retry with LDL" in msg


def test_affine_expressions_evaluate_as_matrices():
    """The expression algebra of sdp.py against plain numpy at a random point."""
    rng = np.random.default_rng(3)
    prob = Program()
    Y = prob.symmetric(3)
    W = prob.real(3, 2)
    t = prob.real(1)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(2, 3))
    x = rng.normal(size=prob.nv)
    Yv, Wv, tv = Y.value(x), W.value(x), t.value(x)[0, 0]
    assert np.allclose(Yv, Yv.T)
    E = block([[A @ Y + Y @ A.T - 2.0 * Y, W], [W.T, t.times_eye(2) + B @ B.T]])
    ref = np.block([[A @ Yv + Yv @ A.T - 2.0 * Yv, Wv], [Wv.T, tv * np.eye(2) + B @ B.T]])
    assert np.allclose(E.value(x), ref, rtol=1e-13, atol=1e-13)
    assert Y.trace().value(x)[0, 0] == pytest.approx(np.trace(Yv))
    G, h, dims = Program.cone(_single(E, prob))
    assert dims["s"] == [5] and np.allclose(h - G @ x, ref.T.ravel())
    assert sdp.sparse(G).size == G.shape


def _single(E, prob):
    prob.lmis = [E]
    return prob


def _slope_fd(fn, data, alpha, h=1e-5):
    """Finite difference of ``s(alpha)`` of second order [s]: central, one-sided at 0."""
    A_s, B_s, p, box_s, f = data

    def s(a):
        return fn(A_s, B_s, p, a, box_s, f).s

    if alpha - h < 0:
        return (-3.0 * s(alpha) + 4.0 * s(alpha + h) - s(alpha + 2 * h)) / (2 * h)
    return (s(alpha + h) - s(alpha - h)) / (2 * h)


@pytest.mark.parametrize("name", ["paper_circle", "straight_line"])
def test_margin_slope_agrees_with_picos_and_a_finite_difference(name, config_design):
    """``ds/dalpha`` from the vertex LMIs' multipliers (envelope theorem, the slope the
    Newton search of ``max_decay`` steps with): the direct form equals picos's (duals of
    the same solve), and both equal a finite difference of ``s`` itself (independent:
    no multipliers) to 1e-4 of its size; a slope built with ``Y`` for ``2 Y`` must not."""
    spec, design = config_design(name)
    data = _c2_data(spec)
    A_s, B_s, p, box_s, f = data
    alpha = design.attrs["alpha"]
    for a in (0.0, 0.5 * alpha, alpha, spec.design.max_decay_upper):
        ref = lmi.c2_margin(A_s, B_s, p, a, box_s, f)
        new = lmi_direct.c2_margin(A_s, B_s, p, a, box_s, f)
        assert ref.slope is not None and new.slope is not None and new.slope < 0
        assert new.slope == pytest.approx(ref.slope, rel=TOL, abs=TOL)
        fd = _slope_fd(lmi_direct.c2_margin, data, a)
        assert new.slope == pytest.approx(fd, rel=1e-4)
        assert 0.5 * new.slope != pytest.approx(fd, rel=0.1)  # the mutation: Y for 2 Y


def test_blocks_read_cvxopt_cone_vectors():
    """``sdp._blocks``: a cone vector of two symmetric blocks (column-major, CVXOPT's
    layout, only the lower triangle meaningful) back to the matrices."""
    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(2, 2))
    A, B = A + A.T, B + B.T
    lowA, lowB = np.tril(A), np.tril(B)  # the upper triangle left zero, as CVXOPT may
    z = np.concatenate([lowA.ravel(order="F"), lowB.ravel(order="F")])
    got = sdp._blocks(z, [3, 2])
    np.testing.assert_array_equal(got[0], A)
    np.testing.assert_array_equal(got[1], B)


def test_near_root_solve_is_the_ldl_fallback_solve(config_design):
    """C.2's final feasibility solve near the largest decay rate starts with LDL
    (``lmi.NEAR_ROOT_OPTIONS``): there CHOL ends "unknown" and the default strategy falls
    back to the same LDL solve, so both give the same answer, in fewer iterations."""
    spec, design = config_design("paper_circle")
    A_s, B_s, p, box_s, f = _c2_data(spec)
    a = design.attrs["alpha"]
    r0 = lmi_direct.solve_c2(A_s, B_s, p, a, box_s, f, spec.design.margin)
    r1 = lmi_direct.solve_c2(A_s, B_s, p, a, box_s, f, spec.design.margin,
                             lmi.NEAR_ROOT_OPTIONS)
    r2 = lmi.solve_c2(A_s, B_s, p, a, box_s, f, spec.design.margin, lmi.NEAR_ROOT_OPTIONS)
    assert r0.status == r1.status == r2.status
    _same_arrays(r1.Y, r0.Y)
    _same_arrays(r1.W, r0.W)
    _same_arrays(r2.W, r1.W)
