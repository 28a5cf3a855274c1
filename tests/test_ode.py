"""pfctl.ode.dopri5 against closed forms and scipy's RK45."""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pfctl.ode import dopri5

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
    np.testing.assert_allclose(X1[:, 3:6], X2[:, 3:6], atol=1e-5)


def _lists(f):
    return lambda t, y: f(t, np.array(y)).tolist()


@pytest.mark.parametrize("n", [2, 7, 11])
def test_dopri5_scalar_takes_dopri5s_steps(n):
    """The float-list integrator is dopri5 to round-off: the same accepted and rejected
    steps (evaluation count), samples within 1e-13, an event at the same time; n = 11
    exercises numpy's unrolled sum in the error norm."""
    from pfctl.ode import dopri5_scalar

    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n)) - 2.0 * np.eye(n)

    def f(t, y):
        return A @ y + np.sin(y) + np.cos(3.0 * t)

    y0 = rng.normal(size=n)
    t = np.linspace(0.0, 6.0, 61)
    ev = [lambda t, y: 5.0 - abs(y[0])]
    a = dopri5(f, (0, 6), y0, t, rtol=1e-7, atol=1e-9, events=ev)
    b = dopri5_scalar(_lists(f), (0, 6), y0, t, rtol=1e-7, atol=1e-9, events=ev)
    assert (a.nfev, a.nsteps, a.success, a.message) == (b.nfev, b.nsteps, b.success,
                                                         b.message)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(b.y, a.y, rtol=1e-12, atol=1e-13)
    for ea, eb in zip(a.t_events, b.t_events):
        np.testing.assert_allclose(eb, ea, rtol=1e-12)


def test_dopri5_scalar_closed_form_and_event():
    from pfctl.ode import _sumsq, dopri5_scalar

    f = lambda t, y: [y[1], -y[0]]  # noqa: E731
    t = np.linspace(0, 20, 81)
    r = dopri5_scalar(f, (0, 20), [1.0, 0.0], t, rtol=1e-9, atol=1e-12)
    assert r.success and r.y.shape == (81, 2)
    np.testing.assert_allclose(r.y[:, 0], np.cos(t), atol=1e-7)
    r = dopri5_scalar(f, (0, 20), [1.0, 0.0], np.linspace(0, 20, 41), rtol=1e-9,
                      atol=1e-12, events=[lambda t, y: y[0] + 0.5])
    assert r.t_events[0][0] == pytest.approx(2 * np.pi / 3, abs=1e-7)
    assert r.t[-1] <= r.t_events[0][0]
    for m in (3, 8, 11, 17, 130):  # numpy's order of summation, bitwise
        rng = np.random.default_rng(m)
        x = rng.normal(size=m) * 10.0 ** rng.uniform(-8, 8, size=m)  # rounding shows
        assert _sumsq(x.tolist()) == float(np.add.reduce(x * x))
