"""pfctl.bench: the sweep benchmark."""

from __future__ import annotations

import pytest

from pfctl.bench import benchmark


@pytest.mark.slow
def test_benchmark_reports_both_rates():
    b = benchmark(n=4)
    assert b["scenarios"] == 4
    assert b["batched_per_s"] > 0 and b["one_at_a_time_per_s"] > 0
    assert b["ratio"] == pytest.approx(b["batched_per_s"] / b["one_at_a_time_per_s"])
    assert b["max_final_y1_difference_m"] < 1e-6
    if "compiled_per_s" in b:
        assert b["compiled_ratio"] == pytest.approx(b["compiled_per_s"]
                                                    / b["one_at_a_time_per_s"])
        assert b["compiled_max_final_y1_difference_m"] < 1e-6




def test_naive_euler_is_euler_and_logs_every_step():
    """Against the closed form of Euler on x' = -x: x_k = (1 - dt)^k x_0; the preallocated
    log holds state and rate of every step."""
    import numpy as np

    from pfctl.bench import naive_euler

    X0 = np.array([1.0, -2.0, 0.5])
    X, log, in_rhs = naive_euler(lambda t, x: -x, X0, t_final=2.0, rate=50.0)
    k = np.arange(100)[:, None]
    np.testing.assert_allclose(log[:, :3], (1 - 0.02) ** k * X0, rtol=1e-12)
    np.testing.assert_allclose(log[:, 3:], -log[:, :3], rtol=0, atol=0)
    np.testing.assert_allclose(X, (1 - 0.02) ** 100 * X0, rtol=1e-12)
    assert log.shape == (100, 6) and in_rhs is None
    Xt, logt, in_rhs = naive_euler(lambda t, x: -x, X0, t_final=2.0, rate=50.0, timed=True)
    assert np.array_equal(logt, log) and np.array_equal(Xt, X) and in_rhs >= 0


def test_compiled_euler_is_the_same_euler(config_design):
    """The compiled naive baseline (pfctl.ode_jit.euler) takes the steps of naive_euler on
    the scalar kernel (same rhs to round-off, same update): equal to round-off."""
    import numpy as np

    pytest.importorskip("numba")
    from pfctl import ode_jit
    from pfctl.bench import naive_euler
    from pfctl.kernel import make_rhs
    from pfctl.simulate import build_loop, start

    spec, d = config_design("paper_circle")
    loop, X0 = start(build_loop(spec, d), spec)
    X, log = ode_jit.euler(loop, X0, 20.0)
    Xp, logp, _ = naive_euler(make_rhs(loop), X0, 20.0)
    assert log.shape == logp.shape == (1000, 14)
    np.testing.assert_allclose(log, logp, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(X, Xp, rtol=1e-10)


@pytest.mark.slow
def test_floors_and_baseline_are_measured():
    from pfctl.bench import baseline_loop, numpy_floor, python_floor

    assert baseline_loop() > 0 and python_floor() > 0 and numpy_floor(rows=8) > 0



def test_the_two_sides_of_a_ratio_run_alternately():
    from pfctl.bench import _paired

    calls = []
    (wa, ca), (wb, cb), out_a, out_b = _paired(lambda: calls.append("a") or 1,
                                               lambda: calls.append("b") or 2, repeat=3)
    assert calls == ["a", "a", "b", "b"] * 3 and (out_a, out_b) == (1, 2)
    assert min(wa, ca, wb, cb) >= 0
