"""Engine choice by batch size (pfctl.simulate.simulate_many ``batch_min``, the sweep's
tasks): a group below the threshold runs one at a time on the scalar kernel, exactly as
:func:`pfctl.simulate.simulate`; at or above it, batched. The sweep's tasks ask for the
compiled engine (``compiled=True``), which takes a group of any size it covers; the others
follow the threshold."""

import numpy as np

from pfctl.simulate import BATCH_MIN, simulate, simulate_many
from pfctl.spec import Spec


def _specs(base, n):
    out = []
    for i in range(n):
        data = base.model_dump()
        data["simulation"].update(t_final=15.0)
        data["simulation"]["initial"]["y"] = -350.0 + 10.0 * i
        out.append(Spec.model_validate(data))
    return out


def test_small_groups_run_on_the_scalar_kernel(config_design):
    base, d = config_design("paper_circle")
    specs = _specs(base, 2)
    small = simulate_many(specs, d, batch_min=3)
    for s, t in zip(specs, small):
        one = simulate(s, d)
        assert t.stats.rhs == "kernel" and t.stats.batch_size is None
        np.testing.assert_array_equal(t["eta"], one["eta"])
    big = simulate_many(specs, d, batch_min=2)
    assert [t.stats.rhs for t in big] == ["batched", "batched"]
    assert [t.stats.batch_size for t in big] == [2, 2]
    # the two engines agree to the integrator's tolerance, not bitwise
    for a, b in zip(small, big):
        np.testing.assert_allclose(a["eta"], b["eta"], rtol=1e-5, atol=1e-3)


def test_sweep_task_uses_the_threshold(config_design):
    from pfctl import kernel_jit
    from pfctl.sweep.tasks import simulate_many as task_many

    base, d = config_design("paper_circle")
    assert 1 < BATCH_MIN < 125
    out = task_many(_specs(base, 2), d)
    want = "compiled" if kernel_jit.available() else "kernel"
    assert [t.stats.rhs for t in out] == [want, want]
    # a loop the compiled engine does not cover (thrust states) follows the threshold
    lagged = [Spec.model_validate({**s.model_dump(), "vessel": {
        **s.model_dump()["vessel"], "thruster_time_constant": 1.0}}) for s in _specs(base, 2)]
    assert [t.stats.rhs for t in task_many(lagged, d)] == ["kernel", "kernel"]
