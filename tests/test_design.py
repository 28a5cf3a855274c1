"""The design stage: tightness of max_decay, C.2 on a dense grid, C.3, refusals."""

from pathlib import Path

import numpy as np
import pytest

from pfctl import vessel as vessel_mod
from pfctl.design import lmi
from pfctl.design.polytope import c3_margin, decay_certified, polytope
from pfctl.design.synthesis import recheck_c2, synthesize
from pfctl.errors import InfeasibleError
from pfctl.io.yamlspec import load_spec, spec_from_mapping
from pfctl.verify.lmi_grid import check_c2, parameter_grid

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def circle():
    spec, _ = load_spec(ROOT / "configs" / "paper_circle.yaml")
    return spec, synthesize(spec)


def _with(spec, **design):
    d = spec.model_dump()
    d["design"].update(design)
    return spec_from_mapping(d)


def _scaled(spec):
    ves = vessel_mod.from_spec(spec.vessel)
    poly = polytope(ves, spec.design.parameter.min, spec.design.parameter.max)
    A_s, B_s = poly.scaled()
    box = lmi.box_corners(spec.design.input_bound.velocity_error) @ np.linalg.inv(poly.S).T
    return poly, A_s, B_s, box


@pytest.mark.slow
def test_max_decay_is_tight(circle):
    spec, d = circle
    alpha = d.attrs["alpha"]
    assert 0.01 < alpha < spec.design.max_decay_upper
    poly, A_s, B_s, box = _scaled(spec)
    f = spec.design.input_bound.fraction
    ok = lmi.solve_c2(A_s, B_s, poly.p_index, alpha, box, f)
    assert ok.Y is not None
    recheck_c2(poly, ok.W, ok.Y, alpha, f, box)  # raises if the SI certificate fails
    worse = lmi.solve_c2(A_s, B_s, poly.p_index, alpha + 1e-3, box, f)
    if worse.Y is not None:  # the solver may return a point: its SI recheck must fail
        with pytest.raises(InfeasibleError):
            recheck_c2(poly, worse.W, worse.Y, alpha + 1e-3, f, box)


def test_c2_holds_on_1001_grid(circle):
    spec, d = circle
    ves = vessel_mod.from_spec(spec.vessel)
    grid = parameter_grid(d, 1001)
    chk = check_c2(d, ves.A_at, grid)
    assert chk.status == "pass"
    assert chk.margin >= d.attrs["alpha"] - 1e-6
    # Independent of the Lyapunov test: a decay rate alpha bounds the spectral abscissa.
    p = grid[:, 0]
    lam = (p - p.min()) / (p.max() - p.min())
    W = (1 - lam)[:, None, None] * d.W_ends()[0] + lam[:, None, None] * d.W_ends()[1]
    F = ves.A(p) + d.B @ (W @ d.P)
    assert np.linalg.eigvals(F).real.max() <= -d.attrs["alpha"] + 1e-6


def test_design_records_contract(circle):
    _, d = circle
    n = d.vertices.shape[0]
    assert d.W.shape == d.K.shape == d.A.shape == d.D.shape == (n, 3, 3)
    np.testing.assert_allclose(d.B, np.linalg.inv(d.M) @ d.B_u)
    np.testing.assert_allclose(d.K, d.W @ d.P)
    np.testing.assert_allclose(d.A, -np.linalg.solve(d.M, d.D))
    for key in ("alpha", "b1", "b2", "b3", "mu", "region", "objective", "solver", "status",
                "margin_c2", "margin_c3", "solve_time"):
        assert key in d.attrs
    assert np.linalg.eigvalsh(d.P).min() > 0
    # P is normalized by the ellipsoid: the velocity-error box lies inside z^T P z <= 1.
    assert d.attrs["box_in_ellipsoid"] <= 1 + 1e-6


def test_c3_kz_is_min_trace_and_tight(circle):
    spec, d = circle
    a = d.attrs
    F = d.A + d.B @ d.K
    m = c3_margin(d.Kz, d.P, F, a["b1"], a["b2"], a["b3"], a["mu"])
    assert m.min() > 0
    shrunk = c3_margin(0.98 * d.Kz, d.P, F, a["b1"], a["b2"], a["b3"], a["mu"])
    assert shrunk.min() < 0


def test_recheck_refuses_flipped_gains(circle):
    spec, d = circle
    poly, A_s, B_s, box = _scaled(spec)
    res = lmi.solve_c2(A_s, B_s, poly.p_index, 0.01, box, spec.design.input_bound.fraction)
    with pytest.raises(InfeasibleError, match="certificate failed"):
        recheck_c2(poly, -res.W, res.Y, 0.01, None, box)


@pytest.mark.slow
def test_infeasible_design_is_refused(circle, tmp_path):
    spec, _ = circle
    fast = _with(spec, objective="feasible", decay_rate=1.0)
    with pytest.raises(InfeasibleError, match="C.2 infeasible"):
        synthesize(fast)
    # Through the CLI: exit 3, one line, no file.
    import yaml
    from typer.testing import CliRunner

    from pfctl.cli import app

    cfg = tmp_path / "fast.yaml"
    cfg.write_text(yaml.safe_dump(fast.model_dump(mode="json")))
    res = CliRunner().invoke(app, ["design", str(cfg), "--out", str(tmp_path / "run")])
    assert res.exit_code == 3
    assert "C.2 infeasible for decay rate 1.0" in res.output
    assert not (tmp_path / "run" / "design.h5").exists()
    # With a tiny input bound the best decay is the open-loop one (zero gain is feasible)
    # where the open loop is stable with margin (p in [0.5, 1]: -0.0114 1/s, docs/theory.md
    # sec. 2.2); over the shipped range, unstable above 1.853 m/s, it is infeasible.
    tiny = {"fraction": 1e-4, "velocity_error": [0.5, 0.2, 0.01]}
    low = spec.model_dump()
    low["design"].update(input_bound=tiny, parameter={"min": 0.5, "max": 1.0})
    low["guidance"]["u_d"] = 1.0
    slow = synthesize(spec_from_mapping(low))
    assert slow.attrs["alpha"] == pytest.approx(0.0114, abs=1e-3)
    with pytest.raises(InfeasibleError, match="C.2 infeasible at decay 0"):
        synthesize(_with(spec, input_bound=tiny))


@pytest.mark.slow
def test_feasible_and_input_bound_objectives(circle):
    spec, _ = circle
    d1 = synthesize(_with(spec, objective="feasible", decay_rate=0.05))
    F = d1.A + d1.B @ d1.K
    assert decay_certified(F, d1.P).min() >= 0.05 - 1e-6
    d2 = synthesize(_with(spec, objective="input_bound", decay_rate=0.05))
    fstar = d2.attrs["input_bound"]
    assert fstar < spec.design.input_bound.fraction  # less force needed than allowed
    poly, A_s, B_s, box = _scaled(spec)
    below = lmi.solve_c2(A_s, B_s, poly.p_index, 0.05, box, 0.97 * fstar)
    if below.Y is not None:
        with pytest.raises(InfeasibleError):
            chk = recheck_c2(poly, below.W, below.Y, 0.05, None, box)
            if chk["input_gain"] > 0.97 * fstar * (1 + 1e-6):
                raise InfeasibleError("bound exceeded")


@pytest.mark.slow
def test_box_of_uncertain_parameters(circle):
    spec, _ = circle
    d = spec.model_dump()
    d["vessel"]["uncertainty"] = [{"name": "yaw_damping", "D_coef": [[0, 0, 0], [0, 0, 0],
                                                                       [0, 0, 3.85e8]],
                                   "min": -0.2, "max": 0.2}]
    s = spec_from_mapping(d)
    des = synthesize(s)
    assert des.vertices.shape == (4, 2)
    # The gain does not depend on the unmeasured parameter.
    p = des.vertices[:, 0]
    for pv in np.unique(p):
        rows = des.W[p == pv]
        np.testing.assert_allclose(rows[0], rows[1])
    ves = vessel_mod.from_spec(s.vessel)
    chk = check_c2(des, ves.A_at, parameter_grid(des, 201, ves.q_range))
    assert chk.status == "pass"


def test_recheck_enforces_input_bound_and_box(circle):
    spec, _ = circle
    poly, A_s, B_s, box = _scaled(spec)
    f = spec.design.input_bound.fraction
    res = lmi.solve_c2(A_s, B_s, poly.p_index, 0.01, box, f)
    recheck_c2(poly, res.W, res.Y, 0.01, f, box)
    with pytest.raises(InfeasibleError, match="input bound"):
        recheck_c2(poly, 1e4 * res.W, 1e4 * res.Y, 0.01, f, box)  # same K, gain x 100
    with pytest.raises(InfeasibleError, match="not inside the ellipsoid"):
        recheck_c2(poly, 0.5 * res.W, 0.5 * res.Y, 0.01, f, box)  # ellipsoid shrunk


def test_design_error_keeps_the_recheck_reason(circle):
    """Regression: when the solver returns a point whose SI recheck fails, the design
    error read "C.2 infeasible ... (solver: feasible)" and lost what failed. A real solve
    at the certified maximum decay, rechecked at a decay 1e-3 above it (the tightness case
    above), must give an error that carries the recheck's reason."""
    from pfctl.design.synthesis import c2_infeasible, certify_c2

    spec, d = circle
    alpha = d.attrs["alpha"]
    poly, A_s, B_s, box = _scaled(spec)
    f = spec.design.input_bound.fraction
    res = lmi.solve_c2(A_s, B_s, poly.p_index, alpha, box, f)
    assert res.status == lmi.SolveStatus.FEASIBLE and res.status == "feasible"
    assert certify_c2(poly, res, alpha, box).certified
    failed = certify_c2(poly, res, alpha + 1e-3, box)  # the solver's point, a higher claim
    assert not failed.certified
    with pytest.raises(InfeasibleError) as info:
        recheck_c2(poly, res.W, res.Y, alpha + 1e-3, f, box)
    for objective in ("max_decay", "feasible"):
        text = str(c2_infeasible(failed, objective, alpha + 1e-3, f))
        assert "solver: feasible, but the SI recheck failed: " in text, text
        assert str(info.value) in text, text
        assert "decay" in str(info.value) and "1/s < required" in str(info.value)


def test_infeasible_design_names_the_solver_status(circle):
    """Through synthesize: a decay rate no gain reaches is refused with the solver's
    status (an enum member, printed as PICOS's word)."""
    spec, _ = circle
    with pytest.raises(InfeasibleError) as info:
        synthesize(_with(spec, objective="feasible", decay_rate=50.0))
    text = str(info.value)
    assert text.startswith("C.2 infeasible for decay rate 50.0 1/s with input bound"), text
    assert "(solver: " in text and "SolveStatus" not in text, text


def _rank_deficient_problem():
    """A real problem on which CVXOPT raises with the unregularized LDL2 KKT solver
    ("Rank(A) < p or Rank([G; A]) < n"): two proportional equality constraints."""
    import picos

    P = picos.Problem()
    Y = picos.SymmetricVariable("Y", 3)
    W = picos.RealVariable("W", (3, 3))
    P.add_constraint(Y >> 0)
    P.add_constraint(((Y & W.T) // (W & np.eye(3))) >> 0)
    P.add_constraint(picos.trace(Y) == 1)
    P.add_constraint(2 * picos.trace(Y) == 2)
    P.set_objective("min", picos.trace(Y))
    return P, Y


def test_cvxopt_crash_is_retried_once_then_reported():
    from pfctl.design.lmi import SolveStatus, _solve

    crash = {"cvxopt_kktsolver": "ldl2", "cvxopt_kktreg": 1e-9}
    P, Y = _rank_deficient_problem()
    status, msg, _ = _solve(P, first=crash)       # crashes, the LDL retry solves it
    assert status == SolveStatus.FEASIBLE and "retried with LDL after ValueError" in msg
    assert np.trace(np.array(Y.value)) == pytest.approx(1.0, abs=1e-6)
    P, _ = _rank_deficient_problem()
    import pfctl.design.lmi as lmi_mod

    saved = dict(lmi_mod.RETRY_OPTIONS)
    try:  # a retry that crashes too: one line, status "solver failure", no exception
        lmi_mod.RETRY_OPTIONS.clear()
        lmi_mod.RETRY_OPTIONS.update(crash)
        status, msg, _ = _solve(P, first=crash)
    finally:
        lmi_mod.RETRY_OPTIONS.clear()
        lmi_mod.RETRY_OPTIONS.update(saved)
    assert status == SolveStatus.FAILURE and "\n" not in msg and "retry with LDL" in msg


@pytest.mark.slow
def test_root_finding_beats_bisection_and_brackets_the_margin_root(circle):
    """The margin root finder against plain bisection from the same start: no lower
    certified rate (within the tolerance), fewer solves; the margin s(alpha) is >= the
    strictness at the certified rate and below it 1e-3 above (the same tightness)."""
    from pfctl.design.synthesis import _bisect, _raise_to_certified, certify_c2

    spec, d = circle
    poly, A_s, B_s, box = _scaled(spec)
    f, m, tol = (spec.design.input_bound.fraction, spec.design.margin,
                 spec.design.bisection_tol)
    n = [0]

    def attempt(alpha, bound):
        n[0] += 1
        res = lmi.solve_c2(A_s, B_s, poly.p_index, alpha, box, bound, m)
        return certify_c2(poly, res, alpha, box)

    lo, best = _raise_to_certified(poly, attempt(0.0, f), 0.0, box)
    a_bis, _ = _bisect(attempt, poly, box, f, lo, spec.design.max_decay_upper, best, tol)
    solves_bisection = n[0] + 1   # + the attempt at the upper end synthesize makes
    alpha = d.attrs["alpha"]
    assert alpha >= a_bis - tol
    assert d.attrs["solves"] < solves_bisection
    s_at = lmi.c2_margin(A_s, B_s, poly.p_index, alpha, box, f).s
    s_above = lmi.c2_margin(A_s, B_s, poly.p_index, alpha + 1e-3, box, f).s
    assert s_at >= m * (1 - 1e-3) and s_above < m


def test_distinct_gives_np_unique_values():
    """polytope.distinct (np.unique without its numpy.ma import) on curvature lists."""
    from pfctl.design.polytope import distinct

    rng = np.random.default_rng(5)
    for v in ([0.0], [1 / 300, 0.0, -1 / 300, 0.0, 1 / 300], rng.normal(size=50).round(1),
              np.zeros(0)):
        got, want = distinct(v), np.unique(np.asarray(v, float))
        assert got.dtype == want.dtype and np.array_equal(got, want)


OLD_SOLVES = {"standard": 11, "descriptor": 10}
"""Solves of ``max_decay`` by Illinois regula falsi on the margin (before the Newton
search) on the shipped configs, measured: the Newton search must make fewer."""


def _search(spec, slope_scale=1.0):
    """``_max_decay`` on a spec's standard-form C.2 (real solves) with counting closures
    as ``synthesize`` builds them; ``slope_scale`` scales the slope the search sees (None:
    no slope). Returns ``(alpha, attempt, solves)``."""
    from pfctl.design import lmi_direct
    from pfctl.design.synthesis import _max_decay, certify_c2

    d = spec.design
    poly, A_s, B_s, box = _scaled(spec)
    f, n = d.input_bound.fraction, [0]

    def attempt(alpha, bound, first=None):
        n[0] += 1
        res = lmi_direct.solve_c2(A_s, B_s, poly.p_index, alpha, box, bound, d.margin, first)
        return certify_c2(poly, res, alpha, box)

    def margin_at(alpha):
        n[0] += 1
        r = lmi_direct.c2_margin(A_s, B_s, poly.p_index, alpha, box, f)
        if r.s is None:
            return None
        return r.s, None if slope_scale is None or r.slope is None else slope_scale * r.slope

    alpha, best = _max_decay(attempt, margin_at, poly, box, f, d.max_decay_upper,
                             d.bisection_tol, d.margin, d.objective)
    return alpha, best, n[0]


def _tight(spec, alpha):
    """The margin of C.2 (picos reference) a tolerance above ``alpha`` is below the
    strictness: C.2 is not feasible there."""
    poly, A_s, B_s, box = _scaled(spec)
    d = spec.design
    above = lmi.c2_margin(A_s, B_s, poly.p_index, alpha + d.bisection_tol, box,
                          d.input_bound.fraction)
    return above.s is not None and above.s < d.margin


@pytest.mark.parametrize("fraction", [0.5, 0.3, 0.8])
def test_newton_search_is_certified_tight_and_cheaper(circle, fraction):
    """The Newton search on the margin: its rate is certified in SI (the exact decay of
    ``F = A + B K`` in ``P``, recomputed here at every corner), C.2 fails a tolerance
    above it (picos reference), and it takes fewer solves than regula falsi did; on input
    bounds other than the shipped one too (other margin curves)."""
    spec, _ = circle
    spec = spec if fraction == 0.5 else _with(spec, input_bound={
        "fraction": fraction, "velocity_error": list(spec.design.input_bound.velocity_error)})
    alpha, best, solves = _search(spec)
    assert best.certified
    poly = _scaled(spec)[0]
    chk = best.margins
    F = poly.A + poly.B @ chk["K"]
    assert decay_certified(F, chk["P"]).min() >= alpha - 1e-9
    assert _tight(spec, alpha)
    if fraction == 0.5:
        assert solves < OLD_SOLVES["standard"]


@pytest.mark.parametrize("slope_scale", [None, 0.3, 2.0, 4.0, 10.0, 1e6])
def test_newton_search_safeguards_give_the_same_rate(circle, slope_scale):
    """A missing slope (secant steps), one too small (Newton overshoots the bracket) or
    too large (short steps from below, each a fraction of the gap): the search still ends
    at a certified rate within the tolerance of the one with the true slope, C.2 failing a
    tolerance above it. A slope too steep or missing is replaced by the secant through the
    previous solve (``_checked_slope``), so it costs no more solves than regula falsi did
    (before: 19 / 36 / 57 / 57 solves for 2x / 4x / 10x / 1e6x, 19 without a slope)."""
    spec, d = circle
    alpha, best, solves = _search(spec, slope_scale)
    assert best.certified
    assert abs(alpha - d.attrs["alpha"]) <= spec.design.bisection_tol
    assert _tight(spec, alpha)
    if slope_scale is None or slope_scale > 1:
        assert solves <= OLD_SOLVES["standard"]


def test_design_solves_attribute_counts_the_solves(circle, monkeypatch):
    """design.h5's ``solves`` is the number of C.2 solves the search made (the real
    solvers, counted on the way), and fewer than before on every shipped standard config
    (they share the design problem; uncertain_inertia: test_uncertain_inertia.py)."""
    from pfctl.design import lmi_direct

    spec, d = circle
    n = [0]
    for name in ("c2_margin", "solve_c2"):
        real = getattr(lmi_direct, name)

        def counted(*a, _real=real, **k):
            n[0] += 1
            return _real(*a, **k)

        monkeypatch.setattr(lmi_direct, name, counted)
    again = synthesize(spec)
    assert again.attrs["solves"] == n[0] == d.attrs["solves"] < OLD_SOLVES["standard"]
    assert again.attrs["alpha"] == d.attrs["alpha"]


def _with_margin_fault(monkeypatch, at_call: int, value):
    """``lmi_direct.c2_margin`` whose ``at_call``-th solve returns the margin ``value``."""
    from dataclasses import replace

    from pfctl.design import lmi_direct

    real, n = lmi_direct.c2_margin, [0]

    def faulty(*a, **k):
        n[0] += 1
        r = real(*a, **k)
        return replace(r, s=value) if n[0] == at_call else r

    monkeypatch.setattr(lmi_direct, "c2_margin", faulty)


def test_a_nan_margin_is_a_failed_solve(circle, monkeypatch):
    """A NaN margin (the second solve) is a failed solve: bisection takes over from the
    bracket known so far and ends at the rate of the search without the fault, within the
    tolerance (it was read as "C.2 fails there": certified, but 60 % low)."""
    spec, d = circle
    _with_margin_fault(monkeypatch, 2, float("nan"))
    again = synthesize(spec)
    assert abs(again.attrs["alpha"] - d.attrs["alpha"]) <= spec.design.bisection_tol
    assert _tight(spec, again.attrs["alpha"])


def test_a_fallback_bisection_reports_no_rate_above_the_upper_end(circle, monkeypatch):
    """With ``max_decay_upper`` below the largest rate and a failed margin solve, the
    fallback bisection raises its attempts to their certified rates; the rate reported is
    ``max_decay_upper``, as without the failure (it was 0.0571 for an upper end of 0.05)."""
    spec, _ = circle
    low = spec.model_copy(update={"design": spec.design.model_copy(
        update={"max_decay_upper": 0.05})})
    plain = synthesize(low).attrs["alpha"]
    _with_margin_fault(monkeypatch, 2, None)
    faulty = synthesize(low).attrs["alpha"]
    assert plain == faulty == 0.05
