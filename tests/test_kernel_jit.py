"""The compiled engine (pfctl.kernel_jit, pfctl.ode_jit) against the pure-Python kernel and
the batched reference integrator, and its contract (what it refuses).

The compiled right-hand side must equal pfctl.kernel.make_rhs (the reference for it, itself
tested against ClosedLoop.rhs in tests/test_kernel.py) on the random and saturated states
of the kernel's tests; a 1e-9 change of one packed constant must be caught. Whole runs must
follow pfctl.ode.dopri5_rows on the reference (same status and end; states within the
integration's round-off amplification), and a row's result must not depend on its batch.
"""

import copy
import dataclasses

import numpy as np
import pytest
from test_kernel import (
    LOOP_VARIANTS,
    TOL,
    _loop_variant,
    _spec_variant,
    end_states,
    mismatch,
    random_states,
)

from pfctl import kernel, kernel_jit, ode_jit
from pfctl.simulate import _integrate_rows, build_loop, loop_rows, simulate_many

pytest.importorskip("numba")

JIT_SPEC_VARIANTS = ["truth_current", "nominal_current", "paper_law", "ccw_circle",
                     "waypoints"]


def compiled_rhs(loop):
    """``rhs(t, X)`` of the compiled kernel for a started one-row loop."""
    packed = kernel_jit.pack(loop)

    def rhs(t, X):
        out = np.empty(7)
        kernel_jit.rhs_into(*packed[:-1], packed[-1][0], np.ascontiguousarray(X, float),
                            out)
        return out

    return rhs


def _started(loop, X):
    return loop.started(X[0])


def _check(loop, seed):
    assert kernel_jit.uncovered(loop) is None
    rng = np.random.default_rng(seed)
    X = np.vstack([random_states(loop, rng), end_states(loop)])
    loop = _started(loop, X)
    ref, fast = kernel.make_rhs(loop), compiled_rhs(loop)
    with np.errstate(all="ignore"):
        R = np.array([ref(0.0, x) for x in X])
        K = np.array([fast(0.0, x) for x in X])
    assert np.all(np.isfinite(R))
    assert mismatch(K, R) <= TOL
    return loop, X


@pytest.fixture
def circle(config_design):
    spec, d = config_design("paper_circle")
    return spec, d, build_loop(spec, d)


def test_compiled_rhs_matches_the_kernel_with_saturation(circle):
    loop, X = _check(circle[2], 1)
    alloc = loop.allocator
    f = loop.evaluate(X)["tau_cmd"] @ alloc.T_pinv.T  # pseudo-inverse thrusts

    assert np.count_nonzero(np.any(np.abs(f) > alloc.f_max, axis=1)) >= 20


@pytest.mark.parametrize("name", JIT_SPEC_VARIANTS)
def test_compiled_rhs_matches_the_kernel_on_variants(config_design, circle_spec_dict,
                                                     make_spec, name):
    spec = make_spec(_spec_variant(circle_spec_dict, name))
    _check(build_loop(spec, config_design("paper_circle")[1]), 2)


@pytest.mark.parametrize("name", LOOP_VARIANTS)
def test_compiled_rhs_matches_the_kernel_on_loop_variants(circle, name):
    _check(_loop_variant(circle[2], name), 3)


def test_a_perturbed_constant_is_detected(circle):
    loop = circle[2]
    rng = np.random.default_rng(4)
    X = random_states(loop, rng)
    loop = _started(loop, X)
    packed = kernel_jit.pack(loop)
    R = np.array([kernel.make_rhs(loop)(0.0, x) for x in X])
    for arr, idx in ((packed[1], 4), (packed[2], (6, 0)), (packed[-1], (0, 9))):
        k = next(i for i, a in enumerate(packed) if a is arr)
        bad = [a.copy() for a in packed]
        for a, b in zip(packed, bad):  # the same types (read-only maps stay read-only)
            b.flags.writeable = a.flags.writeable
        bad[k][idx] *= 1 + 1e-9
        out = np.empty((len(X), 7))
        for i, x in enumerate(X):
            kernel_jit.rhs_into(*bad[:-1], bad[-1][0], x, out[i])
        assert mismatch(out, R) > TOL, f"packed[{k}][{idx}]"


def test_the_compiled_laws_are_the_kernels_and_others_are_refused(circle):
    """A law the kernel gains must get its compiled branch before it is compiled."""
    assert kernel_jit.JIT_LAWS == kernel.KERNEL_LAWS
    loop = circle[2]
    other = dataclasses.replace(loop, controller=dataclasses.replace(
        loop.controller, law="feedforward_current"))
    assert "feedforward_current" in kernel_jit.uncovered(other)


def test_loops_outside_the_contract_are_refused(config_design, circle_spec_dict, make_spec,
                                                circle):
    spec = make_spec(_spec_variant(circle_spec_dict, "time_constants"))
    lag = build_loop(spec, config_design("paper_circle")[1])
    assert "states" in kernel_jit.uncovered(lag)
    with pytest.raises(kernel.KernelNotCovered):
        kernel_jit.pack(lag.started(lag.initial_state(np.zeros(3), np.zeros(3))))
    # the sweep's call falls back to the reference engines, and says so
    trajs = simulate_many([spec, spec], config_design("paper_circle")[1], batch_min=2,
                          compiled=True)
    assert {t.attrs["integrator_rhs"] for t in trajs} == {"batched"}
    unstarted = circle[2]
    with pytest.raises(kernel.KernelNotCovered, match="not started"):
        kernel_jit.pack(unstarted)


def _mc_specs(circle_spec_dict, make_spec, n, max_cross_track=None):
    rng = np.random.default_rng(7)
    out = []
    for _ in range(n):
        d = _spec_variant(copy.deepcopy(circle_spec_dict), "truth_current")
        sim = d["simulation"]
        sim["plant"] = dict(sim["plant"], M_scale=list(rng.uniform(0.8, 1.2, 3)),
                            D_scale=list(rng.uniform(0.8, 1.2, 3)),
                            current=dict(speed=float(rng.uniform(0, 0.3)),
                                         direction=float(rng.uniform(0, 6.28))))
        away = max_cross_track is not None and len(out) % 2  # heading west, away from it
        sim["initial"] = dict(x=float(rng.uniform(-680, -640)), y=float(rng.uniform(-50, 50)),
                              psi=3.0 if away else float(rng.uniform(-0.5, 0.5)), u=2.0,
                              v=0.0, r=0.0)
        sim["t_final"], sim["rtol"], sim["atol"] = 150.0, 1e-8, 1e-10  # as sweep_mc
        if max_cross_track is not None:
            sim["max_cross_track"] = max_cross_track
        out.append(make_spec(d))
    return out


def _runs(specs, design, compiled):
    loop = loop_rows(specs, design)
    return _integrate_rows(loop, specs, compiled=compiled)[1]


@pytest.mark.parametrize("limit", [None, 390.0])
def test_compiled_runs_follow_the_batched_reference(config_design, circle_spec_dict,
                                                    make_spec, limit):
    """Same status, end and sample count; states within 1e-6 of their scale (the batched
    reference and the scalar kernel differ from each other by as much: the saturated
    allocation makes the step sequence sensitive to round-off). ``limit``: a cross-track
    limit some runs cross (terminal event, located by bisection)."""
    design = config_design("paper_circle")[1]
    specs = _mc_specs(circle_spec_dict, make_spec, 6, limit)
    ref, jit = _runs(specs, design, False), _runs(specs, design, True)
    statuses = set()
    for a, b in zip(ref, jit):
        statuses.add(a.status)
        assert a.status == b.status and a.X.shape == b.X.shape
        assert b.stats.rhs == "compiled" and a.stats.rhs == "batched"
        assert abs(a.stats.t_end - b.stats.t_end) <= 1e-6 * max(1.0, a.stats.t_end)
        scale = np.max(np.abs(a.X), axis=0) + 1.0
        assert np.max(np.abs(a.X - b.X) / scale) < 1e-6
        assert abs(a.stats.nfev - b.stats.nfev) <= 0.05 * a.stats.nfev
    if limit is not None:
        assert len(statuses) == 2  # some runs end at the limit, some do not


def test_a_row_does_not_depend_on_its_batch(config_design, circle_spec_dict, make_spec):
    design = config_design("paper_circle")[1]
    specs = _mc_specs(circle_spec_dict, make_spec, 4)
    many = _runs(specs, design, True)
    for i in (0, 3):
        one = _runs([specs[i]], design, True)[0]
        assert np.array_equal(one.X, many[i].X) and one.stats.nfev == many[i].stats.nfev


def test_warm_loads_without_error():
    ode_jit.warm()
    assert kernel_jit.available()


def test_the_warm_up_has_the_signature_of_real_calls(config_design, circle_spec_dict,
                                                      make_spec):
    """The sweep's workers load the compiled engine by ode_jit.warm (trivial_pack): a real
    call, with and without an allocator (read-only active-set maps), must find that
    signature, not compile another one in a worker's first chunk."""
    ode_jit.warm()
    design = config_design("paper_circle")[1]
    specs = _mc_specs(circle_spec_dict, make_spec, 2)
    _runs(specs, design, True)
    d = _spec_variant(copy.deepcopy(circle_spec_dict), "truth_current")
    d["simulation"]["t_final"] = 5.0
    plain = make_spec(d)
    loop = loop_rows([plain], design)
    assert loop.allocator is not None
    no_alloc = dataclasses.replace(loop, allocator=None)
    X0 = no_alloc.initial_state(np.array([[-660.0, 0.0, 0.0]]), np.array([[2.0, 0.0, 0.0]]))
    ode_jit.dopri5_rows(no_alloc.started(X0), X0, np.linspace(0, 5, 6), 1e3, 1e3)
    assert len(ode_jit._rows.signatures) == 1, ode_jit._rows.signatures


def test_the_integrators_cache_follows_the_kernels_source():
    """numba's cache keys ode_jit's functions by ode_jit.py alone, and they carry the kernel
    compiled into them: ode_jit.py records kernel_jit.py's hash, so that an edit of the
    kernel changes ode_jit.py too (and its cached functions are compiled again)."""
    import hashlib
    from pathlib import Path

    src = Path(kernel_jit.__file__).read_bytes()
    assert ode_jit.KERNEL_SHA256 == hashlib.sha256(src).hexdigest(), (
        "pfctl/kernel_jit.py changed: set ode_jit.KERNEL_SHA256 to "
        f"{hashlib.sha256(src).hexdigest()!r}")


# ------------------------------------------------- the lean paths, each against the plain one
def test_the_events_reuse_the_cross_track_error_of_the_rhs(config_design, circle_spec_dict,
                                                           make_spec):
    """The integrator takes an accepted step's |y1| event from the rhs at the new state
    (rhs_y1): bitwise the event function's own (events_into), on the circle and on a
    waypoint path (several segments), heading branch k0 != 0 included."""
    design = config_design("paper_circle")[1]
    for name in ("ccw_circle", "waypoints"):
        loop = build_loop(make_spec(_spec_variant(circle_spec_dict, name)), design)
        X = random_states(loop, np.random.default_rng(5))
        loop = _started(loop, X)
        packed = kernel_jit.pack(loop)
        kernel_jit.set_limits(packed[1], 40.0, 5.0)
        rows = packed[-1].copy()
        rows[0, kernel_jit._R_K0] = 2.0  # another heading branch: y1 does not depend on it
        out, g_ref, g = np.empty(7), np.empty(4), np.empty(4)
        for x in X:
            for R in (packed[-1][0], rows[0]):
                y1 = kernel_jit.rhs_y1(*packed[:-1], R, x, out)
                kernel_jit.events_into(packed[0], packed[1], x, g_ref)
                kernel_jit.events_y1(packed[1], y1, x, g)
                assert np.array_equal(g, g_ref)


def test_rhs_many_is_rhs_into(circle):
    loop, X = _check(circle[2], 6)
    packed = kernel_jit.pack(loop)
    many = np.empty_like(X)
    kernel_jit.rhs_many(*packed[:-1], packed[-1][0], X, many)
    one = np.empty_like(X)
    for i, x in enumerate(X):
        kernel_jit.rhs_into(*packed[:-1], packed[-1][0], x, one[i])
    assert np.array_equal(many, one)


def test_the_segment_bisection_is_searchsorted(config_design, circle_spec_dict, make_spec):
    loop = build_loop(make_spec(_spec_variant(circle_spec_dict, "waypoints")),
                      config_design("paper_circle")[1])
    s0 = np.ascontiguousarray(loop.path.s0, float)
    assert s0.size > 2
    path = np.vstack([s0, np.zeros((4, s0.size))])
    rng = np.random.default_rng(8)
    for s in np.concatenate([s0, np.nextafter(s0, -np.inf), np.nextafter(s0, np.inf),
                             rng.uniform(-10, s0[-1] + 10, 200), [np.inf, -np.inf, np.nan]]):
        i = np.searchsorted(s0, s, side="right") - 1
        assert kernel_jit._segment(path, s0.size, s) == min(max(i, 0), s0.size - 1), s


def _box_pattern_by_pattern(sc, fmax, Tm, GH, ce, free, signT, tc):
    """The box solution as the compiled kernel had it first (every pattern scanned whole)."""
    n, P = fmax.size, ce.shape[1]
    w = [tc[j] / sc[kernel_jit._TM0 + j] for j in range(3)]
    best, kbest = np.inf, 0
    for k in range(P):
        vmax = -np.inf
        for i in range(n):
            x = (w[0] * GH[0, i * P + k] + w[1] * GH[1, i * P + k]
                 + w[2] * GH[2, i * P + k]) + ce[i, k]
            gi = (w[0] * GH[0, (n + i) * P + k] + w[1] * GH[1, (n + i) * P + k]
                  + w[2] * GH[2, (n + i) * P + k]) + ce[n + i, k]
            vi = abs(x) * free[i, k] - free[i, k] + signT[i, k] * gi
            if vi > vmax or vi != vi:
                vmax = vi
        if vmax < best:
            best, kbest = vmax, k
    f = []
    for i in range(n):
        x = (w[0] * GH[0, i * P + kbest] + w[1] * GH[1, i * P + kbest]
             + w[2] * GH[2, i * P + kbest]) + ce[i, kbest]
        f.append((-1.0 if x < -1.0 else (1.0 if x > 1.0 else x)) * fmax[i])
    return tuple(sum(Tm[r, j] * f[j] for j in range(n)) for r in range(3)), np.array(f)


def test_the_box_scan_with_early_exit_is_the_full_scan(circle):
    """_box stops a pattern's scan once it cannot be the best: the same pattern and the same
    bits as scanning every pattern whole, and the allocator's box solution."""
    loop = circle[2]
    X = random_states(loop, np.random.default_rng(9))
    loop = _started(loop, X)
    packed = kernel_jit.pack(loop)
    sc, (Tp, fmax, Tm, GH, ce, free, signT) = packed[1], packed[3:10]
    tau = loop.evaluate(X)["tau_cmd"]
    sat = np.any(np.abs(tau @ Tp.T) > fmax, axis=1)
    assert np.count_nonzero(sat) >= 20
    ref = loop.allocator.solve_box(tau[sat])
    for t, f_ref in zip(tau[sat], ref):
        got = kernel_jit._box(sc, fmax, Tm, GH, ce, free, signT, *t)
        want, f = _box_pattern_by_pattern(sc, fmax, Tm, GH, ce, free, signT, t)
        assert got == want
        np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-9 * np.max(fmax))


def test_the_dense_coefficients_once_per_step_are_odes_continuous_extension():
    from pfctl import ode

    rng = np.random.default_rng(10)
    for _ in range(20):
        y0, K, h = rng.normal(size=7), rng.normal(size=(7, 7)), float(rng.uniform(0.01, 2))
        Q = np.empty((4, 7))
        ode_jit._dense_coeffs(K, Q)
        for theta in (0.0, 0.3, 1.0):
            got, alone = np.empty(7), np.empty(7)
            ode_jit._dense_at(y0, h, Q, theta, got)
            ode_jit._dense_into(y0, h, K, theta, alone)
            assert np.array_equal(got, alone)
            np.testing.assert_allclose(got, ode._dense(y0, h, K, theta), rtol=1e-14,
                                       atol=1e-14)


def test_private_nrt_option_only_on_checked_numba(monkeypatch):
    """The kernel uses numba's private ``_nrt=False`` only on the numba it was checked on;
    another version (or a development version string) keeps numba's defaults."""
    monkeypatch.setattr(kernel_jit, "_numba_version", "0.68.1")
    assert kernel_jit._nrt_off_options() == {"_nrt": False}
    for other in ("0.69.0", "0.58.1", "1.0.0", "0.70.0rc1", "dev"):
        monkeypatch.setattr(kernel_jit, "_numba_version", other)
        assert kernel_jit._nrt_off_options() == {}, other
