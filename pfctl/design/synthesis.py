"""The design stage: C.2 gains, C.1 constants, C.3 ``Kz``, rechecked in SI.

``synthesize(spec) -> Design``. No file I/O; the workflow writes the result.
``synthesize(spec, concurrent=True)`` computes the two certificates of the design that
do not depend on each other (sampled data, thruster lag) in two processes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..build import build
from ..errors import InfeasibleError, SpecError
from ..guidance import c1_constants
from . import lmi, lmi_direct
from .polytope import (
    c3_margin,
    decay_certified,
    descriptor_c2_eigs,
    descriptor_c3_eigs,
    polytope,
    sym,
)

if TYPE_CHECKING:  # annotations only: io.hdf5 imports Design, and simulate no pydantic
    from ..spec import Spec

RECHECK_TOL = 1e-6
"""Allowed shortfall of a rechecked decay rate against the one asked for [1/s]."""


@dataclass(frozen=True)
class Design:
    """A certified design, in SI. Per-corner arrays have a leading corner axis."""

    M: np.ndarray
    B_u: np.ndarray
    B: np.ndarray
    vertices: np.ndarray
    """Corner parameters, rows ``[p, q...]`` [m/s, ...]."""
    D: np.ndarray
    A: np.ndarray
    W: np.ndarray
    K: np.ndarray
    P: np.ndarray
    Kz: np.ndarray
    """Solution of C.3 (min trace)."""
    Kz_law: np.ndarray
    """The Kz the control law uses (``design.kz``)."""
    attrs: dict = field(default_factory=dict)
    """alpha, b1, b2, b3, mu, region, objective, solver, status, margins, timings."""
    M_vertices: np.ndarray | None = None
    """``M(q)`` at each corner (n, 3, 3); None in files from before uncertain inertia
    (then ``M`` at every corner)."""
    B_vertices: np.ndarray | None = None
    """``B(q) = M(q)^-1 B_u`` at each corner (n, 3, 3): ``F = A + B_vertices K`` there.
    ``B`` is the nominal one, the controller's."""
    certificate: dict = field(default_factory=dict)
    """Descriptor-form certificate in scaled units (``descriptor_X3``, ``descriptor_X4``
    (2, 3, 3), ``descriptor_Lambda`` (9, 3)); empty for the standard form."""

    @property
    def p_range(self) -> tuple[float, float]:
        return float(self.vertices[:, 0].min()), float(self.vertices[:, 0].max())

    def W_ends(self) -> np.ndarray:
        """``W`` at ``p_min`` and ``p_max`` (2, 3, 3), from the corners."""
        p = self.vertices[:, 0]
        return np.stack([self.W[np.argmin(p)], self.W[np.argmax(p)]])


def recheck_c2(poly, W_ends_s, Y_s, alpha, bound, box_s, X3_s=None, X4_s=None) -> dict:
    """Recheck C.2 and the input bound in SI without the solver. Returns margins.

    Every certificate the solver returns goes through here before it is used; a failure
    raises :class:`InfeasibleError` whose text says what failed in SI. The exact decay of
    ``F = A + B K`` is checked at every corner. In descriptor form (``X3_s``, ``X4_s``
    given) the corners do not bound the box, so the descriptor LMI itself, which does, is
    rechecked too (docs/theory.md sec. 5.8).
    """
    S, N = poly.S, poly.N
    Y = S @ Y_s @ S
    if np.linalg.eigvalsh(sym(Y)).min() <= 0:
        raise InfeasibleError("design certificate failed: Y is not positive definite")
    P = np.linalg.inv(sym(Y))
    P = sym(P)
    W_ends = N @ W_ends_s @ S
    W = W_ends[poly.p_index]
    K = W @ P
    F = poly.A + poly.B @ K
    a_cert = decay_certified(F, P)
    worst = int(np.argmin(a_cert))
    if a_cert[worst] < alpha - RECHECK_TOL or a_cert[worst] <= 0:
        raise InfeasibleError(
            f"design certificate failed in SI at vertex {worst} "
            f"(theta={poly.theta[worst].tolist()}): decay {a_cert[worst]:.3e} 1/s < "
            f"required {alpha:.3e} 1/s")
    out = {}
    if X3_s is not None:
        lam = descriptor_c2_eigs(poly.M, poly.D, poly.B_u, S, N, poly.p_index, Y_s,
                                 W_ends_s, X3_s, X4_s, alpha - RECHECK_TOL)
        if lam.max() >= 0:
            j = int(np.argmax(lam))
            raise InfeasibleError(
                f"design certificate failed: descriptor C.2 LMI at vertex {j} "
                f"(theta={poly.theta[j].tolist()}) has eigenvalue {lam[j]:.3e} >= 0")
        out["descriptor_c2_margin"] = float(-lam.max())
    Yi = np.linalg.inv(Y_s)
    box_ok = max(float(c @ Yi @ c) for c in box_s)
    gain = max(float(np.linalg.eigvalsh(sym(Ws @ Yi @ Ws.T))[-1]) for Ws in W_ends_s)
    if box_ok > 1 + RECHECK_TOL:
        raise InfeasibleError(f"design certificate failed: the velocity-error box is not "
                              f"inside the ellipsoid (c^T Y^-1 c = {box_ok:.6g} > 1)")
    if bound is not None and np.sqrt(gain) > bound * (1 + RECHECK_TOL):
        raise InfeasibleError(f"design certificate failed: input bound |K z| = "
                              f"{np.sqrt(gain):.6g} > {bound:.6g} on the ellipsoid")
    return dict(P=P, W=W, K=K, F=F, decay_per_vertex=a_cert,
                c2_margin=float(a_cert.min() - alpha),
                box_in_ellipsoid=box_ok, input_gain=float(np.sqrt(gain)), **out)


def _solve_c3(poly, P, F, K, kc, mu, margin):
    """C.3 for ``Kz``, standard or descriptor form, rechecked in SI.

    Returns ``(Kz, status, seconds, margins, certificate)``: ``margins`` are the exact
    C.3 eigenvalues at the corners; ``certificate`` the descriptor data (or empty).
    """
    if not poly.descriptor:
        kz = lmi_direct.solve_c3(P @ F, kc.b1, kc.b2, kc.b3, mu, margin)
        if kz.Kz is None:
            raise InfeasibleError(f"C.3 (Kz) failed (solver: {kz.reason})")
        return kz.Kz, kz.status, kz.seconds, c3_margin(kz.Kz, P, F, kc.b1, kc.b2, kc.b3,
                                                       mu), {}
    G = -poly.D + poly.B_u @ K
    R = np.linalg.inv(poly.B_u @ poly.N)
    kz = lmi.solve_c3_descriptor(P, G, poly.M, poly.S, R, kc.b1, kc.b2, kc.b3, mu, margin)
    if kz.Kz is None:
        raise InfeasibleError(f"C.3 (Kz) failed in descriptor form (solver: {kz.reason}); "
                              "shrink the inertia uncertainty or lower design.mu")
    lam = descriptor_c3_eigs(poly.M, G, poly.B_u, poly.S, poly.N, P, kz.Kz, kz.Lam, kz.a,
                             kc.b1, kc.b2, kc.b3, mu)
    if lam.min() <= 0:
        j = int(np.argmin(lam))
        raise InfeasibleError(f"C.3 certificate failed: descriptor LMI at vertex {j} has "
                              f"eigenvalue {lam[j]:.3e} <= 0")
    cert = dict(descriptor_Lambda=kz.Lam, c3_scale_a=float(kz.a),
                descriptor_c3_margin=float(lam.min()))
    return kz.Kz, kz.status, kz.seconds, c3_margin(kz.Kz, P, F, kc.b1, kc.b2, kc.b3,
                                                   mu), cert


@dataclass(frozen=True)
class C2Attempt:
    """One C.2 solve and its SI recheck: ``margins`` (from :func:`recheck_c2`) when the
    certificate holds, else ``None`` and ``reason`` says why (solver or recheck)."""

    result: lmi.LmiResult
    margins: dict | None
    reason: str = ""

    @property
    def certified(self) -> bool:
        return self.margins is not None


def certify_c2(poly, res: lmi.LmiResult, alpha, box_s) -> C2Attempt:
    """Recheck a C.2 solve in SI; keep the recheck's reason when it fails."""
    if res.Y is None:
        return C2Attempt(res, None, f"solver: {res.reason}")
    try:
        return C2Attempt(res, recheck_c2(poly, res.W, res.Y, alpha, res.bound, box_s,
                                         res.X3, res.X4))
    except InfeasibleError as exc:
        return C2Attempt(res, None, f"solver: {res.reason}, but the SI recheck failed: {exc}")


def c2_infeasible(attempt: C2Attempt, objective: str, alpha: float,
                  fraction: float) -> InfeasibleError:
    """The error of a C.2 design that has no certificate, with the attempt's reason."""
    if objective == "max_decay":
        return InfeasibleError(
            f"C.2 infeasible at decay 0 with input bound {fraction} ({attempt.reason}); "
            "widen design.input_bound.fraction or shrink velocity_error / parameter range")
    return InfeasibleError(
        f"C.2 infeasible for decay rate {alpha} 1/s"
        + (f" with input bound {fraction}" if objective == "feasible" else "")
        + f" ({attempt.reason}); lower design.decay_rate or relax the bounds")


def _raise_to_certified(poly, a: C2Attempt, alpha: float, box_s) -> tuple[float, C2Attempt]:
    """A certified attempt at ``alpha`` proves the decay its certificate has in SI
    (``decay_per_vertex.min() >= alpha``); recheck it there (no solve) and keep the higher
    rate when the recheck (descriptor LMI included) holds."""
    assert a.margins is not None
    a_cert = float(a.margins["decay_per_vertex"].min())
    if a_cert > alpha:
        up = certify_c2(poly, a.result, a_cert, box_s)
        if up.certified:
            return a_cert, up
    return alpha, a


def _bisect(attempt, poly, box_s, f, lo, hi, best, tol) -> tuple[float, C2Attempt]:
    """Plain bisection of the certified decay rate in ``[lo, hi]`` (``lo`` certified by
    ``best``), each certified attempt raised to its own certified rate, but not above the
    search's upper end ``hi`` (a rate certified above it certifies ``hi``)."""
    top = hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        a = attempt(mid, f)
        if a.certified:
            lo, best = _raise_to_certified(poly, a, mid, box_s)
        else:
            hi = mid
    return min(lo, top), best


def _max_decay(attempt, margin_at, poly, box_s, f, upper, tol, margin,
               objective) -> tuple[float, C2Attempt]:
    """The largest certified decay rate in ``[0, upper]`` to within ``tol`` [1/s].

    Safeguarded Newton iteration on the LMI margin ``s(alpha) - margin``
    (:func:`pfctl.design.lmi.c2_margin`: the largest strictness of C.2's vertex LMIs with
    the box and the input bound held, smooth and decreasing in alpha); ``margin_at``
    returns ``(s, ds/dalpha)`` (the slope from the solve's multipliers,
    :func:`pfctl.design.lmi.margin_slope`) or None when the solve failed. Each margin
    solve keeps the bracket ``[a, b]`` (``s(a) >= margin > s(b)``); the Newton step from
    the latest point is taken when it falls inside the bracket, else the bracket is
    bisected (or, before any rate is known to fail, ``upper`` is tried). The search stops
    when a rate ``b`` with ``s(b) < margin`` lies within a quarter tolerance of its own
    Newton root estimate ``r`` (a trial just above the estimate is made when the iterates
    came from below), or when the bracket is half a tolerance wide (``r = a``). The result
    is then solved as before (C.2 feasibility a quarter tolerance below ``r``, min trace
    Y, rechecked in SI by :func:`certify_c2`; the trial at ``a`` if that fails), and the
    certified attempt is raised to the rate its certificate has in SI
    (:func:`_raise_to_certified`): the result is certified and ``b``, at most half a
    tolerance above it (three quarters when the search stopped on the bracket's width),
    is not. The slope only places trials; it certifies nothing. The
    feasibility solve at decay 0 (the certificate of last resort, and the error when C.2
    fails there) is made only when it is needed: the margin at 0 below ``margin``, a
    failed margin solve, or no certified final attempt. When a margin solve fails or the
    final attempt is not certified, plain bisection (:func:`_bisect`) takes over in the
    bracket known so far. Returns ``(alpha, attempt)``.
    """
    def at_zero() -> tuple[float, C2Attempt]:  # the certificate at decay 0, or the error
        first = attempt(0.0, f)
        if not first.certified:
            raise c2_infeasible(first, objective, 0.0, f)
        return _raise_to_certified(poly, first, 0.0, box_s)

    m0 = margin_at(0.0)
    if m0 is None or m0[0] < margin:
        return _bisect(attempt, poly, box_s, f, *at_zero_then(at_zero, upper), tol)
    a, b, b_fails = 0.0, upper, False  # s(a) >= margin; s(b) < margin once b_fails
    x, fx, dx = 0.0, m0[0] - margin, m0[1]
    root, prev = None, None  # prev: the margin solve before (x, fx)
    for _ in range(MAX_BISECTIONS):  # Newton converges in far fewer; a hard stop
        if b_fails and b - a <= 0.5 * tol:
            root = a
            break
        dx = _checked_slope(dx, x, fx, prev)
        r = None if dx is None else x - fx / dx
        if r is not None and fx < 0 and b - r <= 0.25 * tol and r > a:
            root = r  # x = b fails, and its Newton estimate is within a quarter tol
            break
        if r is not None and a < r < b:
            c = r + 0.125 * tol if fx >= 0 and r - x <= 0.25 * tol else r  # straddle
        else:
            c = 0.5 * (a + b) if b_fails else upper
        c = min(max(c, a + 0.25 * tol), b - 0.25 * tol) if b_fails else max(c, a)
        res = margin_at(c)
        if res is None:
            break
        prev = (x, fx)
        x, fx, dx = c, res[0] - margin, res[1]
        if fx >= 0:
            if c >= upper:  # feasible at the upper end of the search
                top = attempt(upper, f)
                if top.certified:
                    return upper, top
                return _bisect(attempt, poly, box_s, f, *at_zero_then(at_zero, upper), tol)
            a = c
        else:
            b, b_fails = c, True
    # The final feasibility solve a quarter tolerance inside the root estimate: right at
    # the root CVXOPT needs ~5x the iterations and may end "unknown".
    lo, best = 0.0, None
    for trial in ((root - 0.25 * tol, a) if root is not None else (a,)):
        if trial <= lo:
            continue
        fin = attempt(trial, f, lmi.NEAR_ROOT_OPTIONS)
        if fin.certified:
            lo, best = _raise_to_certified(poly, fin, trial, box_s)
            break
    if best is None:  # no certified attempt on the margin path: the one at decay 0
        lo, best = at_zero()
    hi = max(b, lo)
    if hi - lo > tol:  # the margin path stopped short: bisect what is left
        return _bisect(attempt, poly, box_s, f, lo, hi, best, tol)
    return lo, best


SLOPE_SECANT_RATIO = 1.5
"""A margin slope steeper than this many times the secant through the previous margin
solve is replaced by the secant (:func:`_checked_slope`)."""


def _checked_slope(dx, x: float, fx: float, prev) -> float | None:
    """The slope the Newton step uses at ``(x, fx)``: the solve's ``dx`` (negative and
    finite, else None), or the secant through the previous solve ``prev`` when ``dx`` is
    more than :data:`SLOPE_SECANT_RATIO` times steeper. On a smooth margin the two agree
    to a few per cent near the root (1.06 at most on the shipped configs); a multiplier
    slope much steeper (a kink of ``s(alpha)``, a degenerate dual) would make every step
    from below cover a fraction of the gap (the review: 36 solves with 4x the slope)."""
    if dx is None or not (dx < 0 and math.isfinite(dx)):
        dx = None
    if prev is None or prev[0] == x:
        return dx
    sec = (fx - prev[1]) / (x - prev[0])
    if not (sec < 0 and math.isfinite(sec)):
        return dx
    if dx is None or dx < SLOPE_SECANT_RATIO * sec:
        return sec
    return dx


def at_zero_then(at_zero, upper: float) -> tuple[float, float, C2Attempt]:
    """``(lo, upper, best)`` for :func:`_bisect` from the certificate at decay 0."""
    lo, best = at_zero()
    return lo, upper, best


MAX_BISECTIONS = 40
"""Most bisection steps of ``max_decay`` (log2(upper / tol); the spec's ranges allow 27)."""


def check_termination(spec: Spec) -> None:
    """Termination guards of the synthesis, before any solve (issue 17, D07, D08): the
    bisection ends within :data:`MAX_BISECTIONS` solves and the box has at most
    ``spec.MAX_CORNERS`` corners. The spec's ranges already imply both; this keeps the
    guarantee next to the loops whatever a caller builds."""
    from ..spec import MAX_CORNERS

    d = spec.design
    if d.objective == "max_decay":
        n = math.ceil(math.log2(max(d.max_decay_upper / d.bisection_tol, 1.0)))
        if n > MAX_BISECTIONS:
            raise SpecError("design.bisection_tol", f"{d.bisection_tol:g} 1/s with "
                            f"design.max_decay_upper = {d.max_decay_upper:g} 1/s needs {n} "
                            f"bisection solves; expected at most {MAX_BISECTIONS}")
    corners = 2 ** len(spec.vessel.uncertainty)
    if corners > MAX_CORNERS:
        raise SpecError("vessel.uncertainty", f"{corners} box corners; expected at most "
                        f"{MAX_CORNERS}")


def finite_law_gain(Kz_law: np.ndarray, mode: str) -> np.ndarray:
    """``Kz_law`` if finite, else InfeasibleError naming the key (D11: a ``kz.scale`` that
    overflows the C.3 solution must not give a "certified" design with an infinite law)."""
    if not np.all(np.isfinite(Kz_law)):
        raise InfeasibleError(f"design.kz: the law's Kz (mode {mode}) is not finite; lower "
                              "design.kz.scale")
    return Kz_law


def synthesize(spec: Spec, concurrent: bool = False) -> Design:
    """Solve C.2 (objective per spec), compute C.1's constants and solve C.3; then the
    sampled-data and thruster-lag certificates of the design.

    ``concurrent``: compute the thruster-lag certificate in a forked child
    (:func:`pfctl.forkjoin.fork_call`) while this process computes the sampled-data one
    (two idle cores: ~0.04 s less wall time on paper_circle). Both are pure functions of the
    frozen design, so the numbers are the same, bit for bit; the attributes are added in
    the same order. Off by default (a sweep's workers are processes already); where
    forking is not possible, serial."""
    d = spec.design
    check_termination(spec)
    model = build(spec)
    ves, path, law = model.vessel, model.path, model.guidance
    poly = polytope(ves, d.parameter.min, d.parameter.max)
    A_s, B_s = poly.scaled()
    E_s, Dd_s = poly.scaled_descriptor()
    box_s = lmi.box_corners(d.input_bound.velocity_error) @ np.linalg.inv(poly.S).T
    f = d.input_bound.fraction
    solves = 0
    seconds = 0.0

    def attempt(alpha, bound, first: dict | None = None) -> C2Attempt:
        nonlocal solves, seconds
        if poly.descriptor:
            res = lmi.solve_c2_descriptor(E_s, Dd_s, poly.p_index, alpha, box_s, bound,
                                          d.margin, first)
        else:
            res = lmi_direct.solve_c2(A_s, B_s, poly.p_index, alpha, box_s, bound, d.margin,
                                      first)
        solves += 1
        seconds += res.seconds
        return certify_c2(poly, res, alpha, box_s)

    def margin_at(alpha) -> tuple[float, float | None] | None:
        nonlocal solves, seconds
        if poly.descriptor:
            r = lmi.c2_margin(None, None, poly.p_index, alpha, box_s, f, E_s, Dd_s)
        else:
            r = lmi_direct.c2_margin(A_s, B_s, poly.p_index, alpha, box_s, f)
        solves += 1
        seconds += r.seconds
        if r.s is None or not math.isfinite(r.s):  # a NaN margin is a failed solve
            return None
        return r.s, r.slope

    if d.objective == "max_decay":
        alpha, best = _max_decay(attempt, margin_at, poly, box_s, f, d.max_decay_upper,
                                 d.bisection_tol, d.margin, d.objective)
    else:
        alpha = d.decay_rate
        best = attempt(alpha, f if d.objective == "feasible" else None)
        if not best.certified:
            raise c2_infeasible(best, d.objective, alpha, f)
    res, chk = best.result, best.margins
    assert chk is not None and res.bound is not None  # a certified attempt has both

    kc = c1_constants(law, path.max_curvature, d.R_y, d.R_s)
    P, F = chk["P"], chk["F"]
    Kz, kz_status, kz_seconds, c3, c3_cert = _solve_c3(poly, P, F, chk["K"], kc, d.mu,
                                                       d.margin)
    seconds += kz_seconds
    if c3.min() <= 0:
        j = int(np.argmin(c3))
        raise InfeasibleError(f"C.3 certificate failed in SI at vertex {j}: "
                              f"smallest eigenvalue {c3[j]:.3e}")
    if d.kz.mode == "c3":
        Kz_law = d.kz.scale * Kz
    elif d.kz.mode == "zero":
        Kz_law = np.zeros((3, 3))
    else:
        Kz_law = np.array(d.kz.value, float)
    with np.errstate(over="ignore", invalid="ignore"):
        Kz_law = finite_law_gain(np.asarray(Kz_law, float), d.kz.mode)
    attrs = dict(
        alpha=float(alpha), b1=kc.b1, b2=kc.b2, b3=kc.b3, mu=float(d.mu),
        region=f"|y1| <= {kc.R_y:g} m, |s1| <= {kc.R_s:g} m, all headings",
        R_y=kc.R_y, R_s=kc.R_s, ddelta_max=kc.ddelta_max,
        kappa_max=path.max_curvature,
        objective=d.objective, status=str(res.status),
        solver=f"picos+{lmi.SOLVER}" if poly.descriptor else lmi_direct.SOLVER,
        kz_status=str(kz_status), kz_mode=d.kz.mode,
        c2_form="descriptor" if poly.descriptor else "standard",
        margin_c2=chk["c2_margin"], margin_c3=float(c3.min()),
        decay_per_vertex=chk["decay_per_vertex"].tolist(),
        input_bound=float(res.bound), input_gain=chk["input_gain"],
        box_in_ellipsoid=chk["box_in_ellipsoid"],
        solve_time=float(seconds), solves=solves,
        velocity_error_box=list(d.input_bound.velocity_error),
        scaling_S=np.diag(poly.S).tolist(), scaling_N=np.diag(poly.N).tolist(),
    )
    if poly.descriptor:
        attrs.update(descriptor_c2_margin=chk["descriptor_c2_margin"],
                     descriptor_c3_margin=c3_cert["descriptor_c3_margin"],
                     c3_scale_a=c3_cert["c3_scale_a"])
        certificate = dict(descriptor_X3=res.X3, descriptor_X4=res.X4,
                           descriptor_Lambda=c3_cert["descriptor_Lambda"])
    else:
        certificate = {}
    design = Design(M=ves.M, B_u=ves.B_u, B=ves.B, vertices=poly.theta, D=poly.D, A=poly.A,
                    W=chk["W"], K=chk["K"], P=P, Kz=Kz, Kz_law=Kz_law, attrs=attrs,
                    M_vertices=poly.M, B_vertices=poly.B, certificate=certificate)
    if not concurrent or ves.thrusters is None:  # no thrusters: no lag certificate to fork
        attrs.update(sampled_attrs(spec, design, ves, law, path))
        attrs.update(lag_attrs(spec, design, ves, law, path))
        return design
    from ..forkjoin import fork_call
    from . import lag, sampled  # noqa: F401 - imported once, before the fork

    with fork_call(lag_attrs, spec, design, ves, law, path) as lagged:
        attrs.update(sampled_attrs(spec, design, ves, law, path))
        attrs.update(lagged.result())
    return design


def lag_attrs(spec: Spec, design: Design, ves, law, path) -> dict:
    """The thruster-lag certificate (:func:`.lag.summary`) as ``lag_*`` attributes of
    ``design.h5`` [s, 1/s, -]: ``T_lag_max`` and its parts; at the configured common time
    constant the rechecked margins and the LMI's ``X``. The whole-loop part is that of the
    feedforward Kaminer law (``lag_scope``); without thrusters, nothing."""
    from . import lag

    if ves.thrusters is None:
        return {}
    sim = spec.simulation
    whole = sim.controller == "kaminer" and sim.law == "feedforward"
    tc = np.asarray(ves.thrusters.time_constant, float)
    common = bool(np.all(tc == tc[0]))
    res = lag.summary(design, ves, law if whole else None, path.k if whole else (),
                      float(tc[0]) if common else 0.0)
    res["lag_common_time_constant"] = common
    res["lag_scope"] = ("velocity loop and whole loop at the path" if whole else
                        "velocity loop only (the whole-loop linearization is of the "
                        "feedforward law)")
    return res


def sampled_attrs(spec: Spec, design: Design, ves, law, path) -> dict:
    """The sampled-data certificate's periods and margins (:func:`.sampled.summary`) as
    ``sampled_*`` attributes of ``design.h5`` [s, -]. The local whole-loop part is that of
    the feedforward Kaminer law; for another controller or law only the velocity loop is
    certified (``sampled_scope`` says which)."""
    from . import sampled

    sim = spec.simulation
    whole = sim.controller == "kaminer" and sim.law == "feedforward"
    out = sampled.summary(design, ves, law if whole else None, path.k if whole else (),
                          sim.sample_time, sim.delay)
    res: dict[str, float | str] = {f"sampled_{k}": float(v) for k, v in out.items()}
    res["sampled_scope"] = "velocity loop and whole loop at the path" if whole else \
        "velocity loop only (the whole-loop linearization is of the feedforward law)"
    return res
