"""``pfctl.runtime``: the numpy reader of the JSON export, against pfctl's own law.

It must reproduce :meth:`pfctl.control.Controller.command` (tau_cmd, s_dot, phi_dot, L) at
the recorded states of every shipped config and at random states, without importing any
of pfctl's code. Norm: ``|tau - tau_ref| / max(|tau_ref|, tau_max)`` per component.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from pfctl import workflows
from pfctl.io import hdf5

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


CONFIGS = ("paper_circle", "straight_line", "lawnmower", "uncertain_inertia", "paper_literal")
RTOL = 1e-9


@pytest.fixture(scope="module")
def runtime_of(config_run, config_design):
    """``runtime_of(name) -> (ExportedController, loop, sim, attrs)`` for a config."""
    from pfctl.runtime import ExportedController
    from pfctl.simulate import build_loop

    cache = {}

    def get(name):
        if name not in cache:
            spec, d = config_design(name)
            run = config_run(name)
            workflows.run_export(run, "json", run / "json", allow_uncertified=True)
            rt = ExportedController.load(run / "json" / "pfctl_controller.json")
            traj = hdf5.read_sim(run / "sim.h5")
            sim, attrs = traj.data, traj.attrs
            cache[name] = (rt, build_loop(spec, d), sim, attrs)
        return cache[name]

    return get


def _err(a, ref, scale):
    return float(np.max(np.abs(a - ref) / np.maximum(np.abs(ref), scale)))


@pytest.mark.parametrize("name", CONFIGS)
def test_runtime_reproduces_controller_at_recorded_states(name, runtime_of):
    rt, loop, sim, attrs = runtime_of(name)
    xc = sim["xc"]  # /sim/xc: the controller states, s first
    np.testing.assert_array_equal(xc[:, 0], sim["s"])
    got = rt.signals(sim["eta"], sim["nu"], xc)
    ref = loop.controller.command(sim["eta"], sim["nu"], sim["s"], loop.path, xc[:, 1])
    tau_max = np.asarray(attrs["tau_max"])
    assert _err(got["tau"], ref["tau_cmd"], tau_max) <= RTOL
    assert _err(got["tau"], sim["tau_cmd"], tau_max) <= RTOL
    Vd = loop.controller.kin.V_d
    applied = np.array([loop.s_rate(s, v) for s, v in zip(sim["s"], ref["s_dot"])])
    assert _err(got["xc_dot"][:, 0], applied, Vd) <= RTOL
    for k in ("phi", "phi_dot", "z", "L", "s1", "y1", "psi_f", "delta"):
        scale = np.max(np.abs(ref[k])) + 1e-12
        assert np.max(np.abs(got[k] - ref[k])) <= 1e-9 * scale, k


@pytest.mark.parametrize("name", ["paper_literal", "lawnmower", "uncertain_inertia"])
def test_runtime_at_random_states(name, runtime_of):
    """Off the trajectory, through y1 = 0, both signs of psi_f, outside the speed range."""
    rt, loop, sim, attrs = runtime_of(name)
    rng = np.random.default_rng(7)
    n = 4000
    s = rng.uniform(0, loop.path.length, n)
    p = loop.path.point(s)
    h = loop.path.heading(s)
    y1 = rng.normal(0, 1, n) * rng.choice([1e-3, 5.0, 500.0], n)
    eta = np.column_stack([p[:, 0] - np.sin(h) * y1 + rng.normal(0, 20, n),
                           p[:, 1] + np.cos(h) * y1, h + rng.uniform(-3.1, 3.1, n)])
    nu = np.column_stack([rng.uniform(0.0, 3.5, n), rng.normal(0, 0.3, n),
                          rng.normal(0, 0.01, n)])
    got = rt.signals(eta, nu, np.column_stack([s, 0.0 * s]))  # heading branch k0 = 0
    ref = loop.controller.command(eta, nu, s, loop.path, 0.0)
    assert _err(got["tau"], ref["tau_cmd"], np.asarray(attrs["tau_max"])) <= RTOL
    assert _err(got["phi_dot"][:, 2], ref["phi_dot"][:, 2], 1e-6) <= 1e-8


def test_phi_dot_is_the_time_derivative_of_r_d(runtime_of):
    """Independent of pfctl's AD: phi_dot against a central difference of r_d along the
    motion x_dot = R(psi) nu, s_dot (constant nu over the step)."""
    rt, loop, sim, _ = runtime_of("paper_circle")
    i = np.arange(1, len(sim["t"]), 40)
    eta, nu, s, k0 = sim["eta"][i], sim["nu"][i], sim["s"][i], sim["xc"][i, 1]
    sd = rt.signals(eta, nu, np.column_stack([s, k0]))["s_dot"]
    h = 1e-3
    psi = eta[:, 2]
    vel = np.column_stack([np.cos(psi) * nu[:, 0] - np.sin(psi) * nu[:, 1],
                           np.sin(psi) * nu[:, 0] + np.cos(psi) * nu[:, 1], nu[:, 2]])

    def r_d(dt):
        return rt.signals(eta + dt * vel, nu, np.column_stack([s + dt * sd, k0]))["phi"][:, 2]

    fd = (r_d(h) - r_d(-h)) / (2 * h)
    pd = rt.signals(eta, nu, np.column_stack([s, k0]))["phi_dot"][:, 2]
    np.testing.assert_allclose(pd, fd, rtol=1e-5, atol=1e-10)


def test_runtime_imports_no_pfctl_code():
    import pfctl.runtime as rt

    tree = ast.parse(Path(rt.__file__).read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "relative import in pfctl.runtime"
            mods.add(node.module.split(".")[0])
    assert mods <= {"__future__", "json", "dataclasses", "pathlib", "numpy"}


def test_runtime_refuses_a_foreign_document(runtime_of):
    from pfctl.runtime import ExportedController

    rt, *_ = runtime_of("paper_circle")
    for bad, msg in (({**rt.doc, "format": "other/1"}, "format"),
                     ({**rt.doc, "law": "magic"}, "unknown law")):
        with pytest.raises(ValueError, match=msg):
            ExportedController.from_text(json.dumps(bad))


@pytest.mark.parametrize("name", ["paper_circle", "lawnmower", "current_circle"])
def test_runtime_init_is_the_simulated_start(name, runtime_of):
    """``init(eta0, nu0)`` (as ``pfctl_init``) gives the recorded ``/sim/xc`` at t = 0: s to
    the closest-point search's agreement, every other state exactly (for
    ``feedforward_current``: q_hat = q, V_hat = 0, nu_hat = nu, b_hat = 0); a law without a
    velocity-observer state does not depend on nu."""
    rt, loop, sim, _ = runtime_of(name)
    eta0, nu0, xc0 = sim["eta"][0], sim["nu"][0], sim["xc"][0]
    got = rt.init(eta0, nu0)
    assert got.shape == xc0.shape
    assert abs(got[0] - xc0[0]) <= 1e-9 * max(1.0, loop.path.length)
    np.testing.assert_array_equal(got[1:], xc0[1:])
    other = rt.init(eta0, nu0 + [0.5, -0.2, 0.01])
    if rt.doc["law"] == "feedforward_current":
        np.testing.assert_array_equal(got[6:9], nu0)
        np.testing.assert_array_equal(got[9:], np.zeros(3))
        np.testing.assert_array_equal(other[6:9], nu0 + [0.5, -0.2, 0.01])
        np.testing.assert_array_equal(np.delete(other, [6, 7, 8]), np.delete(got, [6, 7, 8]))
        # the bias observer starts at rest: b_hat_dot = l2 (nu - nu_hat) = 0
        _, xc_dot, _ = rt.law(eta0, nu0, got)
        np.testing.assert_array_equal(xc_dot[9:], np.zeros(3))
    else:
        assert len(got) == 2
        np.testing.assert_array_equal(other, got)
