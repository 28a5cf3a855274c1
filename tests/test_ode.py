"""pfctl.ode.dopri5 against closed forms and scipy's RK45."""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pfctl.ode import _B, _P, dopri5

ROOT = Path(__file__).resolve().parents[1]


def test_harmonic_oscillator_closed_form():
    f = lambda t, y: np.array([y[1], -y[0]])  # noqa: E731
    t = np.linspace(0, 20, 81)
    r = dopri5(f, (0, 20), [1.0, 0.0], t, rtol=1e-9, atol=1e-12)
    assert r.success
    np.testing.assert_allclose(r.y[:, 0], np.cos(t), atol=1e-7)
    ref = solve_ivp(f, (0, 20), [1.0, 0.0], method="RK45", rtol=1e-9, atol=1e-12)
    # Same method and step control: the same number of evaluations within a few steps.
    assert abs(r.nfev - ref.nfev) <= 0.1 * ref.nfev


def test_event_located_on_interpolant():
    f = lambda t, y: np.array([y[1], -y[0]])  # noqa: E731
    r = dopri5(f, (0, 20), [1.0, 0.0], np.linspace(0, 20, 41), rtol=1e-9, atol=1e-12,
               events=[lambda t, y: y[0] + 0.5])
    assert r.t_events[0][0] == pytest.approx(2 * np.pi / 3, abs=1e-7)
    assert r.t[-1] <= r.t_events[0][0]


@pytest.mark.slow
def test_closed_loop_agrees_with_scipy_rk45():
    from pfctl.design.synthesis import synthesize
    from pfctl.io.yamlspec import load_spec, spec_from_mapping
    from pfctl.simulate import build_loop, integrate

    spec, _ = load_spec(ROOT / "configs" / "paper_circle.yaml")
    d = synthesize(spec)
    loop = build_loop(spec, d)
    t1, X1, *_ = integrate(loop, spec)
    dd = spec.model_dump()
    dd["simulation"]["method"] = "RK45"
    t2, X2, *_ = integrate(loop, spec_from_mapping(dd))
    np.testing.assert_allclose(t1, t2)
    np.testing.assert_allclose(X1[:, :2], X2[:, :2], atol=1e-3)  # positions [m]
    # velocities [m/s]: two integrators at the spec's rtol 1e-6 agree to ~10 rtol |u|
    # (u ~ 2 m/s); the largest difference is in v at t ~ 197 s: 8.5e-6 on the design
    # before issue 16's Newton decay search, 1.13e-5 with it
    np.testing.assert_allclose(X1[:, 3:6], X2[:, 3:6], atol=2e-5)


def _one_step_reference(f, y0, h, t):
    """scipy's RK45 (an independent implementation of the same method and of its
    continuous extension) over one accepted step ``(0, h)``, sampled at ``t``."""
    ref = solve_ivp(f, (0, h), y0, method="RK45", first_step=h, rtol=1e-1, atol=1e-1,
                    dense_output=True)
    assert ref.t.size == 2  # one step, accepted
    return ref.sol(t).T


def test_samples_inside_a_step_are_the_continuous_extension():
    # One long step of a nonlinear problem: the samples inside it must be the method's
    # order-4 continuous extension (scipy's RK45.dense_output), to round-off. The cubic
    # Hermite interpolant of the step's ends (used until 2026-12) differs by 5e-4 here.
    f = lambda t, y: np.array([y[1], -np.sin(y[0]) - 0.3 * y[1]])  # noqa: E731
    h, y0 = 0.8, np.array([1.2, -0.4])
    t = np.linspace(0.0, h, 9)
    ref = _one_step_reference(f, y0, h, t)
    r = dopri5(f, (0, h), y0, t, rtol=1e-1, atol=1e-1, first_step=h)
    assert r.nsteps == 1
    np.testing.assert_allclose(r.y, ref, rtol=0, atol=1e-14)
    # dopri5_rows and the compiled engine follow dopri5 (tests/test_batch.py,
    # tests/test_kernel_jit.py), so their samples are this extension too.


def test_continuous_extension_ends_at_the_step_end():
    # theta = 1 gives the 5th-order solution: the rows of P sum to the weights b (and 0
    # for the seventh, FSAL stage); theta = 0 the step's start.
    np.testing.assert_allclose(_P.sum(axis=1), np.append(_B, 0.0), rtol=0, atol=1e-15)


def _lists(g):
    return lambda t, y: g(t, np.array(y))


@pytest.mark.parametrize("n", [2, 7, 11])
def test_dopri5_fast_is_dopri5_bitwise(n):
    """dopri5_fast (events on lists, samples at the end) takes dopri5's steps and gives its
    samples and event times bitwise, with and without an event that ends the run."""
    from pfctl.ode import dopri5_fast

    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n)) - 2.0 * np.eye(n)

    def f(t, y):
        return A @ y + np.sin(y) + np.cos(3.0 * t)

    y0 = rng.normal(size=n)
    t = np.linspace(0.0, 6.0, 61)
    for ev in ([], [lambda t, y: 5.0 - abs(y[0]), lambda t, y: 4.0 - t - 0.1 * y[-1]]):
        a = dopri5(f, (0, 6), y0, t, rtol=1e-7, atol=1e-9, events=ev)
        b = dopri5_fast(f, (0, 6), y0, t, rtol=1e-7, atol=1e-9,
                        events=[_lists(g) for g in ev])
        assert (a.nfev, a.nsteps, a.success, a.message) == (b.nfev, b.nsteps, b.success,
                                                             b.message)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.y, b.y)
        for ea, eb in zip(a.t_events, b.t_events):
            np.testing.assert_array_equal(ea, eb)
    assert any(len(e) for e in b.t_events)  # the event case did end on an event


@pytest.mark.slow
def test_single_runs_are_dopri5_bitwise(config_design):
    """pfctl.simulate.integrate (dopri5_fast, the events in floats) gives the run that
    dopri5 with the array events gives, bitwise: paper_circle and the lawnmower, whose
    kinks make the step control sensitive to any rounding."""
    from pfctl.kernel import make_rhs
    from pfctl.simevents import events
    from pfctl.simulate import MAX_STEPS, _t_eval, build_loop, integrate, start

    for name in ("paper_circle", "lawnmower"):
        spec, d = config_design(name)
        loop, X0 = start(build_loop(spec, d), spec)
        run = integrate(loop, spec)
        sim = spec.simulation
        te = _t_eval(sim)
        ref = dopri5(make_rhs(loop), (0.0, te[-1]), X0, te, rtol=sim.rtol, atol=sim.atol,
                     events=events(loop, spec), max_steps=MAX_STEPS)
        assert run.stats.nfev == ref.nfev
        np.testing.assert_array_equal(run.t, ref.t)
        np.testing.assert_array_equal(run.X, ref.y)


def test_compiled_engine_has_the_same_tableau():
    # numba caches the compiled loop with its globals frozen: the compiled engine writes
    # the tableau out itself, and it must be this one
    from pfctl import ode, ode_jit

    for name in ("_P", "_B", "_E"):
        np.testing.assert_array_equal(getattr(ode_jit, name), np.asarray(getattr(ode, name)),
                                      err_msg=name)


def test_rows_engine_samples_are_dopri5s():
    """dopri5_rows against dopri5, every sample (not only the step ends): rows of
    different stiffness (so they reject and accept at different steps and the stages of a
    row sit at a different index of the active set each step), one ending on an event."""
    from pfctl.ode import dopri5_rows

    rng = np.random.default_rng(7)
    n, N = 3, 12
    A = [rng.normal(size=(n, n)) - (1.0 + 4.0 * i) * np.eye(n) for i in range(N)]
    Y0 = rng.normal(size=(N, n))
    t = np.linspace(0.0, 5.0, 101)

    def f_row(i):
        return lambda tt, y: A[i] @ y + np.sin(3.0 * y)

    def rhs(rows, Y):
        return np.stack([A[i] @ y + np.sin(3.0 * y) for i, y in zip(rows, Y)])

    def events(rows, Y):
        return np.where(np.asarray(rows)[:, None] == 0, 0.2 - np.abs(Y[:, :1] - Y0[0, 0]),
                        np.ones((len(rows), 1)))

    rows, _ = dopri5_rows(rhs, events, Y0, t, rtol=1e-7, atol=1e-9)
    assert rows[0].status == "event"
    for i, r in enumerate(rows):
        ev = [lambda tt, y: 0.2 - abs(y[0] - Y0[0, 0])] if i == 0 else []
        a = dopri5(f_row(i), (0, 5), Y0[i], t, rtol=1e-7, atol=1e-9, events=ev)
        assert len(a.t) == len(r.t) and a.nsteps == r.nsteps, i
        np.testing.assert_allclose(r.y, a.y, rtol=0, atol=1e-10, err_msg=str(i))
