"""First-order and a posteriori ultimate bounds on ``|y1|`` from the loop linearized at the
path (docs/theory.md sec. 6.5a).

:func:`linear_ultimate_bound`: the peak-to-peak (L1) gains of the error dynamics
linearized at the path, fed with the acceleration mismatch ``d`` measured on the run's
tail and the current (first order in the errors, a posteriori in ``d``), and beside it
the same gains fed with the *exact* input of the linear model on the tail,
``w = xi_dot - A (xi - xi0)`` evaluated at the samples (model error, current and the
nonlinear remainder of the error dynamics together), plus the decay of the tail's initial
error: a sound bound on the tail's largest ``|y1|``, a posteriori.
"""

from __future__ import annotations

import functools

import numpy as np


def error_flow(loop, s0: float):
    """``f(xi, w)``: the nominal loop's error rates and ``nu_dot`` at rows ``xi`` (k, 6) =
    ``(s1, y1, psi_F, u, v, r)`` with the target at ``s0`` and inputs ``w`` (k, 5): an
    acceleration added to ``nu_dot`` and a current in the path frame added to
    ``(s1_dot, y1_dot)``. On a segment of constant curvature the rates do not depend on
    where the target is (the error dynamics are autonomous) -> (k, 6)."""
    frame = _frame(loop.path, s0)

    def f(xi, w):
        xi, w = np.atleast_2d(xi), np.atleast_2d(w)
        return _flow(loop, frame, xi, w)

    return f


def _frame(path, s0: float) -> tuple:
    """The path point, heading and its cos, sin at ``s0`` [m] (scalars)."""
    pc, psic = np.asarray(path.point(s0), float), float(path.heading(s0))
    return pc[0], pc[1], psic, np.cos(psic), np.sin(psic), s0


def _flow(loop, frame: tuple, xi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """:func:`error_flow`'s rows; ``frame`` (:func:`_frame`) scalars, or per-row arrays
    of them (rows of several targets in one evaluation of the loop: each row's numbers
    are the ones its own target gives, the loop's rows being computed on their own)."""
    px, py, psic, c, sn, s0 = frame
    X = np.zeros((len(xi), loop.n_states))
    X[:, 0] = px + c * xi[:, 0] - sn * xi[:, 1]
    X[:, 1] = py + sn * xi[:, 0] + c * xi[:, 1]
    X[:, 2] = psic + xi[:, 2]
    X[:, 3:6] = xi[:, 3:6]
    X[:, 6] = s0
    sig = loop.evaluate(0.0, X)
    vc = w[:, 3:5]
    sig["eta_dot"] = sig["eta_dot"] + np.column_stack(
        [c * vc[:, 0] - sn * vc[:, 1], sn * vc[:, 0] + c * vc[:, 1], 0.0 * vc[:, 0]])
    r = np.column_stack(loop.error_rates(sig))
    return np.concatenate([r, sig["nu_dot"] + w[:, :3]], axis=1)


_TAIL_FLOWS: dict = {}
"""(id(loop), s0, xi bytes) -> (loop, rows): the nominal flow at the tails of a chunk's
runs, evaluated together (:func:`prefetch_tail_flows`), each taken once by
:func:`tail_bound`."""


def prefetch_tail_flows(loop, runs: list[tuple[float, np.ndarray]]) -> None:
    """Evaluate ``error_flow(loop, s0)(xi, 0)`` for every ``(s0, xi)`` of ``runs`` in one
    evaluation of the loop (a sweep's chunk: one call instead of one per run, ~1 ms of
    overhead each) and remember the rows until :func:`tail_bound` asks for exactly these
    inputs (same loop, ``s0`` and ``xi`` to the bit; any other input is evaluated there
    as before). Replaces what was remembered before."""
    _TAIL_FLOWS.clear()
    runs = [(float(s0), np.ascontiguousarray(xi, float)) for s0, xi in runs if len(xi)]
    if not runs:
        return
    frames = [_frame(loop.path, s0) for s0, _ in runs]
    counts = [len(xi) for _, xi in runs]
    rows = tuple(np.repeat(np.array([fr[j] for fr in frames], float), counts)
                 for j in range(6))
    xi_all = np.concatenate([xi for _, xi in runs])
    F = _flow(loop, rows, xi_all, np.zeros((len(xi_all), 5)))
    for (s0, xi), part in zip(runs, np.split(F, np.cumsum(counts)[:-1])):
        _TAIL_FLOWS[(id(loop), s0, xi.tobytes())] = (loop, part)


def _tail_flow(loop, s0: float, xi_w: np.ndarray) -> np.ndarray:
    hit = _TAIL_FLOWS.pop((id(loop), s0, np.ascontiguousarray(xi_w).tobytes()), None)
    if hit is not None and hit[0] is loop:
        return hit[1]
    return error_flow(loop, s0)(xi_w, np.zeros((len(xi_w), 5)))


def error_jacobian(loop, s0: float, h=None):
    """Linearization of the closed loop's error dynamics at the path, target at ``s0``.

    State ``xi = (s1, y1, psi_F, u, v, r)``, equilibrium ``(0, 0, -beta_d, phi)`` (on a
    segment of constant curvature the error dynamics are autonomous). Inputs: an
    acceleration disturbance ``d`` added to ``nu_dot`` (3) and a current in the path frame
    added to ``(s1_dot, y1_dot)`` (2). Central differences of the loop's own ``evaluate``
    and ``error_rates`` (the nominal model, ideal actuators). Returns ``(A, B, xi0)``.
    """
    path = loop.path
    kin = loop.controller.kin
    beta = float(np.arctan2(kin.v_d, kin.u_d))
    kappa = float(path.curvature(s0))
    xi0 = np.array([0.0, 0.0, -beta, kin.u_d, kin.v_d, kappa * np.hypot(kin.u_d, kin.v_d)])

    h = np.array([1e-2, 1e-2, 1e-5, 1e-4, 1e-4, 1e-6]) if h is None else np.asarray(h, float)
    # All 22 probes in one evaluation of the vectorized loop (rows are independent: the
    # same numbers as 22 one-row calls, bitwise; tests/test_linear_bound.py checks it).
    I6, I5 = np.eye(6), np.eye(5)
    xs = np.concatenate([xi0 + h[:, None] * I6, xi0 - h[:, None] * I6, np.tile(xi0, (10, 1))])
    ws = np.concatenate([np.zeros((12, 5)), 1e-4 * I5, -1e-4 * I5])
    F = error_flow(loop, s0)(xs, ws)
    A = np.column_stack([(F[k] - F[6 + k]) / (2 * h[k]) for k in range(6)])
    B = np.column_stack([(F[12 + k] - F[17 + k]) / 2e-4 for k in range(5)])
    return A, B, xi0


@functools.lru_cache(maxsize=8)
def _powers(A_bytes: bytes, n_x: int, row: int):
    """What :func:`peak_gains` needs of ``A`` alone, whatever ``B``: the step ``dt``,
    ``E = expm(A dt)``, the rows ``e_row^T E^(m b)`` and the block length ``m``; None if
    ``A`` is not Hurwitz. Cached on ``A``'s bytes: the first-order bound and the tail
    bound of one run ask for the same ``A`` (the same numbers as computing them twice)."""
    from scipy.linalg import expm

    A = np.frombuffer(A_bytes, float).reshape(n_x, n_x)
    ev = np.linalg.eigvals(A)
    if ev.real.max() >= 0:
        return None
    T = 30.0 / -ev.real.max()
    n = 8000  # a multiple of the block length below
    dt = T / n
    E = expm(A * dt)
    # vals[i] = e_row^T E^i B, in blocks of m: (e_row^T E^(m b)) (E^k B), so that the
    # sequential products are m + n/m small ones instead of n.
    m = 80
    Em = np.linalg.matrix_power(E, m)
    rows = np.empty((n // m + 1, n_x))
    rows[0] = np.eye(n_x)[row]
    for b in range(1, len(rows)):
        rows[b] = rows[b - 1] @ Em
    for a in (E, rows):
        a.flags.writeable = False
    return dt, E, rows, m


def peak_gains(A, B, groups, row: int = 1) -> np.ndarray:
    """``int_0^inf |e_row^T exp(A t) B_g| dt`` per group ``g`` of input columns (2-norm
    within a group): the peak-to-peak (L1) gain of a stable linear system,
    ``sup |y| <= sum_g gain_g sup |w_g|``, tight for a constant input whenever the impulse
    response keeps its sign; inf if ``A`` is not Hurwitz. Remembered for the last few
    ``(A, B, groups, row)`` (by their bytes: the same numbers as computing them again)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    return np.array(_gains(A.tobytes(), A.shape[0], B.tobytes(), B.shape[1],
                           tuple(tuple(int(j) for j in g) for g in groups), int(row)))


@functools.lru_cache(maxsize=16)
def _gains(A_bytes: bytes, n_x: int, B_bytes: bytes, n_w: int, groups: tuple,
           row: int) -> np.ndarray:
    B = np.frombuffer(B_bytes, float).reshape(n_x, n_w)
    pw = _powers(A_bytes, n_x, row)
    if pw is None:
        return np.full(B.shape[1], np.inf)
    dt, E, rows, m = pw
    EkB = np.empty((m,) + B.shape)
    EkB[0] = B
    for k in range(1, m):
        EkB[k] = E @ EkB[k - 1]
    # vals[b, k, j] = rows[b] . EkB[k, :, j]: one gemm (einsum's loop took 30x longer)
    vals = (rows[:-1] @ EkB.transpose(1, 0, 2).reshape(n_x, -1)).reshape(-1, B.shape[1])
    vals = np.vstack([vals, rows[-1] @ B])
    # the 2-norm of each group, as np.linalg.norm(vals[:, g], axis=1) computes it
    # (sqrt of the sum of squares; one square per element), without its per-call overhead
    sq = vals * vals
    a = np.column_stack([np.sqrt(sq[:, list(g)[0]]) if len(g) == 1 else
                         np.sqrt(np.add.reduce(sq[:, list(g)], axis=1)) for g in groups])
    out = dt * (a[1:-1].sum(axis=0) + 0.5 * (a[0] + a[-1]))
    out.flags.writeable = False
    return out


_JACOBIANS: dict = {}
"""(id(loop), kappa) -> (loop, (A, B, xi0)): :func:`path_jacobian` of the last loops."""


def linearization_point(path, kappa: float, s_run: float) -> float:
    """Where the error dynamics at curvature ``kappa`` [1/m] are linearized: the middle
    of the path's first segment of that curvature (``kappa`` rounded to 1e-12, as the
    bounds group curvatures), or ``s_run`` [m] if no segment has it. On a segment of
    constant curvature the error dynamics are autonomous (docs/theory.md sec. 6.5a), so
    every point of it gives the same linearization; a fixed one gives every run of a
    path the same ``A`` to the last bit (not a round-off apart from run to run)."""
    k = np.round(np.asarray(path.k, float), 12)
    i = np.flatnonzero(k == float(kappa))
    if not i.size:
        return float(s_run)
    point = float(path.s0[i[0]] + 0.5 * path.seg_len[i[0]])
    # a segment so short (~1e-13 m) that its middle rounds onto the joint would be
    # linearized at the next segment's curvature: the run's own point then
    if float(np.round(float(path.curvature(point)), 12)) != float(kappa):
        return float(s_run)
    return point


def path_jacobian(loop, kappa: float, s_run: float):
    """:func:`error_jacobian` at :func:`linearization_point`: ``(A, B, xi0)``, computed
    once per loop and curvature (the loop is immutable; remembered for the last few)."""
    key = (id(loop), float(kappa))
    hit = _JACOBIANS.get(key)
    if hit is not None and hit[0] is loop:
        return hit[1]
    if len(_JACOBIANS) >= 16:
        _JACOBIANS.clear()
    jac = error_jacobian(loop, linearization_point(loop.path, kappa, s_run))
    for a in jac:
        a.flags.writeable = False
    _JACOBIANS[key] = (loop, jac)
    return jac


@functools.lru_cache(maxsize=8)
def _hurwitz(A_bytes: bytes, n_x: int) -> bool:
    A = np.frombuffer(A_bytes, float).reshape(n_x, n_x)
    return bool(np.linalg.eigvals(A).real.max() < 0)


TRANSIENT_TIMES = 2000
"""The tail bound's transient is the largest ``|e_y1^T e^{A s} delta(t0)|`` over this
many steps (plus one) of the tail."""


@functools.lru_cache(maxsize=8)
def _transient_rows(A_bytes: bytes, n_x: int, dt: float, row: int = 1) -> np.ndarray:
    """``R[i] = e_row^T E^i``, ``E = expm(A dt)``, ``i = 0..TRANSIENT_TIMES`` (built by
    blocks of powers: ``e_row^T E^(m b)`` times ``E^k``, ``k < m``), so that the transient
    of a run is ``max |R delta(t0)|``, one product. Cached on ``A``'s bytes and ``dt``."""
    from scipy.linalg import expm

    A = np.frombuffer(A_bytes, float).reshape(n_x, n_x)
    n, m = TRANSIENT_TIMES, 50
    E = expm(A * dt)
    Ek = np.empty((m, n_x, n_x))  # E^k, k < m
    Ek[0] = np.eye(n_x)
    for k in range(1, m):
        Ek[k] = E @ Ek[k - 1]
    Em = np.linalg.matrix_power(E, m)
    y = np.empty((n // m + 1, n_x))  # e_row^T E^(m b)
    y[0] = np.eye(n_x)[row]
    for b in range(1, len(y)):
        y[b] = y[b - 1] @ Em
    R = np.vstack([(y[:-1] @ Ek).reshape(-1, n_x), y[-1:]])
    R.flags.writeable = False
    return R


TAIL_FRACTION = 0.25
"""The last quarter of a run is its "tail": the steady regime the first-order bound is fed
with (the disturbance measured there)."""


_NOMINAL: dict = {}
"""(vessel, guidance, path, law, id(design)) -> (design, loop): :func:`nominal_loop` of the
last designs (a sweep's chunk asks for the same loop for every scenario)."""


def nominal_loop(spec, design):
    """The nominal closed loop the bounds linearize: the design's law on the nominal
    vessel, ideal actuators (no allocation, no limits). Remembered for the last few
    designs (the loop is immutable; it depends on the spec only through these
    sections)."""
    key = (spec.vessel, spec.guidance, spec.path, spec.simulation.law, id(design))
    hit = _NOMINAL.get(key)
    if hit is not None and hit[0] is design:
        return hit[1]
    if len(_NOMINAL) >= 4:
        _NOMINAL.clear()
    loop = _nominal_loop(spec, design)
    _NOMINAL[key] = (design, loop)
    return loop


def _nominal_loop(spec, design):
    from ..closedloop import ClosedLoop
    from ..control import Controller
    from ..guidance import KinematicLaw
    from ..paths import from_spec as path_from_spec
    from ..vessel import from_spec as vessel_from_spec

    ves = vessel_from_spec(spec.vessel)
    p_min, p_max = design.p_range
    ctrl = Controller(law=spec.simulation.law, kin=KinematicLaw.from_spec(spec.guidance),
                      vessel=ves, W_ends=design.W_ends(), P=design.P, Kz=design.Kz_law,
                      mu=float(design.attrs["mu"]), p_min=p_min, p_max=p_max)
    return ClosedLoop(controller=ctrl, path=path_from_spec(spec.path), vessel=ves,
                      truth=None, allocator=None, limit=False)


def linear_ultimate_bound(spec, design, sim: dict, d: np.ndarray, ok: np.ndarray) -> dict:
    """First-order (linearized) ultimate bound on ``|y1|`` (docs/theory.md sec. 6.5a).

    On each segment curvature met by the run, the error dynamics of the nominal closed
    loop are linearized at the path (:func:`path_jacobian`: at a fixed point of the
    path's segment of that curvature, the same ``A`` for every run of the path); with
    the peak-to-peak gains ``g_j`` of :func:`peak_gains`,
    ``limsup |y1| <= sum_j g_j max|d_j| + g_c |V_c|``, with ``d`` the acceleration
    mismatch measured on the run's tail (last quarter, unsaturated samples) and ``V_c``
    the current. Valid to first order in the errors; a posteriori in ``d``. Returns the
    bound [m], the gains and the tail maxima, and the a posteriori tail bound of
    :func:`tail_bound` (``y1_tail_bound``) with the observed ``tail_abs_y1``.
    """
    loop = nominal_loop(spec, design)
    ves, path = loop.vessel, loop.path
    t = np.asarray(sim["t"], float)
    tail = ok & (t >= t[-1] - TAIL_FRACTION * (t[-1] - t[0]))
    if not tail.any():
        return {"y1_linear_bound": float("inf")}
    d_tail = np.abs(d[tail]).max(axis=0)
    cur = float(spec.simulation.plant.current.speed)
    kap = np.asarray(sim.get("kappa", path.curvature(sim["s"])), float)
    s_all = np.asarray(sim["s"], float)
    _, first = np.unique(np.round(kap, 12), return_index=True)
    bound, gains, jac = 0.0, [], {}
    for i in first:
        A, B, xi0 = path_jacobian(loop, float(np.round(kap[i], 12)), float(s_all[i]))
        jac[float(np.round(kap[i], 12))] = (A, xi0)
        g = peak_gains(A, B, [[0], [1], [2], [3, 4]])
        gains.append(g.tolist())
        bound = max(bound, float(g[:3] @ d_tail + g[3] * cur))
    out = {"y1_linear_bound": bound, "linear_peak_gains": gains,
           "tail_mismatch_max": d_tail.tolist(), "tail_start": float(t[tail][0])}
    if spec.simulation.sample_time > 0:
        # The reconstruction xi' = A xi + w is exact only with the loop's own s_dot; a
        # sampled run holds it between samples, so the a posteriori bound is not offered.
        out["y1_tail_bound_note"] = "not computed for a sampled-data run (held s_dot)"
        return out
    out.update(tail_bound(loop, spec, sim, d, tail_mask(t), ves, design.p_range, jac))
    return out


def tail_inputs(loop, sim: dict, tail: np.ndarray, jacobians: dict | None = None):
    """What :func:`tail_bound` evaluates the nominal flow at: ``(idx, s, s0, A, xi0, err,
    nu, delta, xi_w)`` of the tail samples ``tail`` (a mask), or None where the bound is
    not offered (fewer than two samples, more than one curvature, ``A`` not Hurwitz)."""
    idx = np.flatnonzero(tail)
    s = np.asarray(sim["s"], float)[idx]
    kap = np.round(np.asarray(loop.path.curvature(s), float), 12)
    if idx.size < 2 or np.unique(kap).size != 1:
        return None
    s0 = float(s[0])
    known = (jacobians or {}).get(float(kap[0]))
    A, xi0 = known if known is not None else path_jacobian(loop, float(kap[0]), s0)[::2]
    if not _hurwitz(A.tobytes(), A.shape[0]):
        return None
    err = np.asarray(sim["errors"], float)[idx]
    nu = np.asarray(sim["nu"], float)[idx]
    xi = np.column_stack([err[:, :3], nu])
    delta = xi - xi0
    delta[:, 2] = (delta[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return idx, s, s0, A, xi0, err, nu, delta, xi0 + delta


def tail_mask(t) -> np.ndarray:
    """The run's tail: its last :data:`TAIL_FRACTION` (a mask of the samples ``t``)."""
    t = np.asarray(t, float)
    return t >= t[-1] - TAIL_FRACTION * (t[-1] - t[0])


def tail_bound(loop, spec, sim: dict, d: np.ndarray, tail: np.ndarray, ves,
               p_range, jacobians: dict | None = None) -> dict:
    """A posteriori bound on the largest ``|y1|`` of the run's tail (docs/theory.md
    sec. 6.5a), sound up to the sampling of the inputs.

    With ``delta = xi - xi0`` (``psi_F`` wrapped) and ``A`` the loop linearized at the path
    (:func:`error_jacobian`), the run obeys ``delta' = A delta + w`` *exactly* with
    ``w = xi_dot - A delta``, ``xi_dot`` the run's own rates: the nominal loop's error
    rates at the sample plus the current in the path frame, and ``nu_dot`` of the plant
    (the model's at the recorded ``tau_cmd`` plus the measured ``d``). So on the tail
    ``[t0, t_end]``,

        |y1(t)| <= max_tau |e_y1^T e^{A tau} delta(t0)| + sum_j g_j max_tail |w_j|,

    ``g_j`` the L1 gains of :func:`peak_gains` per state channel. ``w`` splits into the
    nonlinear remainder ``f(xi) - A delta`` of the nominal loop and the external part
    (``d``, current); both are evaluated on the samples, hence a posteriori. Needs a tail
    on one curvature; else ``{}``. ``jacobians``: ``{kappa: (A, xi0)}`` already computed
    (else :func:`path_jacobian` at that curvature). The bound holds for any ``A``
    (``w`` is defined by it), so the linearization point is free.
    """
    inp = tail_inputs(loop, sim, tail, jacobians)
    if inp is None:
        return {}
    idx, s, s0, A, xi0, err, nu, delta, xi_w = inp
    path = loop.path
    f_nom = _tail_flow(loop, s0, xi_w)
    cur = spec.simulation.plant.current
    Vc = cur.speed * np.array([np.cos(cur.direction), np.sin(cur.direction)])
    psi_c = np.asarray(path.heading(s), float)
    c, sn = np.cos(psi_c), np.sin(psi_c)
    tau_cmd = np.asarray(sim["tau_cmd"], float)[idx]
    Dp = ves.D(np.clip(nu[:, 0], *p_range))
    a_model = (tau_cmd - np.einsum("nij,nj->ni", Dp, nu)) @ ves.Minv.T
    xi_dot = np.column_stack([f_nom[:, 0] + c * Vc[0] + sn * Vc[1],
                              f_nom[:, 1] - sn * Vc[0] + c * Vc[1], f_nom[:, 2],
                              a_model + np.asarray(d, float)[idx]])
    lin = delta @ A.T
    w = xi_dot - lin
    g = peak_gains(A, np.eye(6), [[j] for j in range(6)])
    forced = float(g @ np.abs(w).max(axis=0))
    t = np.asarray(sim["t"], float)[idx]
    # transient: max over 2001 times of |e_y1^T e^{A s} delta(t0)|
    R = _transient_rows(A.tobytes(), A.shape[0], float((t[-1] - t[0]) / TRANSIENT_TIMES))
    trans = float(np.abs(R @ delta[0]).max())
    observed = float(np.abs(err[:, 1]).max())
    return {"y1_tail_bound": float(trans + forced), "y1_tail_transient": float(trans),
            "y1_tail_forced": forced, "tail_abs_y1": observed,
            "tail_channel_gains": g.tolist(),
            "tail_input_max": np.abs(w).max(axis=0).tolist(),
            "tail_remainder_max": np.abs(f_nom - lin).max(axis=0).tolist(),
            "tail_external_max": np.abs(xi_dot - f_nom).max(axis=0).tolist()}
