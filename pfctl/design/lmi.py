"""The LMIs of conditions C.2 and C.3, built, solved and read back with PICOS + CVXOPT.

The only module that imports picos. Building, solving and reading back are separate
steps; the caller rechecks every answer in SI (:mod:`pfctl.design.polytope`), so a solver
status is never trusted alone.

C.2 with decay rate ``alpha`` (Boyd et al. 1994, sec. 5.1 and 7.2.1), in scaled units,
with a common ``Y > 0`` and one ``W_i`` per end of the scheduled parameter::

    A_j Y + Y A_j^T + B W_i(j) + W_i(j)^T B^T + 2 alpha Y <= -m I      (every corner j)
    [[1, c^T], [c, Y]] >= 0       (every corner c of the velocity-error box: box in E(Y))
    [[Y, W_i^T], [W_i, f^2 I]] >= 0   (|K z| <= f on E(Y); Boyd et al. 1994, sec. 7.2.3)

C.3 (paper, sec. 2), with the scale ``s`` taken out by congruence::

    [[b1 Kt - (b3^2/s) I, c mu P F_j / sqrt(s)], [., I]] >= m I,   Kz = s Kt,  min trace
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

SOLVER = "cvxopt"
MAX_ITERATIONS = 200


class SolveStatus(str, Enum):
    """Problem status of one LMI solve: PICOS's ``problemStatus`` vocabulary, plus
    ``solver failure`` for a solver that raised. A ``str``, so design.h5 keeps the text.

    A status is never trusted alone: every answer is rechecked in SI
    (:func:`pfctl.design.synthesis.recheck_c2`)."""

    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    INFEASIBLE_OR_UNBOUNDED = "infeasible or unbounded"
    UNKNOWN = "unknown"
    UNSTABLE = "unstable"
    ILLPOSED = "illposed"
    FAILURE = "solver failure"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


@dataclass(frozen=True)
class LmiResult:
    status: SolveStatus
    """The solver's problem status (``feasible`` when it found a point)."""
    Y: np.ndarray | None
    W: np.ndarray | None
    """(2, 3, 3) scaled gains at p_min, p_max."""
    bound: float | None
    """Input bound f achieved [-]."""
    seconds: float
    X3: np.ndarray | None = None
    """Descriptor slack at p_min, p_max (2, 3, 3); None for the standard form."""
    X4: np.ndarray | None = None
    message: str = ""
    """The solver's own text when it failed or reported a status outside the enum."""

    @property
    def reason(self) -> str:
        """``status`` with the solver's text, for messages."""
        return f"{self.status}: {self.message}" if self.message else str(self.status)


def _status(raw) -> tuple[SolveStatus, str]:
    """PICOS's status string as a :class:`SolveStatus` (unknown text is kept)."""
    try:
        return SolveStatus(str(raw)), ""
    except ValueError:
        return SolveStatus.UNKNOWN, str(raw)


NEAR_ROOT_ITERATIONS = 50
"""Iteration cap of C.2's final feasibility solve near the largest decay rate."""

NEAR_ROOT_OPTIONS = {"cvxopt_kktsolver": "ldl", "max_iterations": NEAR_ROOT_ITERATIONS}
"""First-try options of C.2's final feasibility solve near the largest decay rate
(:func:`pfctl.design.synthesis._max_decay`, docs/theory.md sec. 5.4). There CVXOPT's
Cholesky factorization of the KKT system turns singular after ~20 iterations (status
unknown) on every shipped config and the solve starts again with LDL: starting with LDL
gives the same solve (bitwise) without the lost one. The LDL solve converges in 19-25
iterations or stalls at its final point until the cap (seen on uncertain_inertia: 200
iterations, ~1 s, status unknown, the same point to 1e-13 after 40); :data:`NEAR_ROOT_ITERATIONS`
ends such a stall sooner. The answer is rechecked in SI like any other."""

RETRY_OPTIONS = {"cvxopt_kktsolver": "ldl", "cvxopt_kktreg": 1e-9}
"""Options of the one retry after CVXOPT raised: a regularized LDL factorization of the
KKT system instead of CVXOPT's default Cholesky (its crashes are singular KKT systems:
"Rank(A) < p or Rank([G; A]) < n", or a domain error near the feasibility boundary)."""


def _solve(prob, first: dict | None = None) -> tuple[SolveStatus, str, float]:
    """Solve a built problem; returns ``(status, message, seconds)``.

    When CVXOPT raises, the solve is retried once with :data:`RETRY_OPTIONS`; when that
    raises too, the status is ``solver failure`` with the two one-line messages (never an
    exception: the callers treat it as no certificate). ``first``: options of the first
    try (the tests use it to make the first try crash for real)."""
    prob.options.solver = SOLVER
    prob.options.verbosity = 0
    prob.options.primals = None
    # picos lifts CVXOPT's iteration cap; near the feasibility boundary CVXOPT can then
    # iterate for minutes (seen: 77 000 iterations). 200 is twice CVXOPT's own default.
    prob.options.max_iterations = MAX_ITERATIONS
    for key, value in (first or {}).items():
        setattr(prob.options, key, value)
    t0 = time.perf_counter()
    errors = []
    for retry in (False, True):
        if retry:
            for key, value in RETRY_OPTIONS.items():
                setattr(prob.options, key, value)
        try:
            sol = prob.solve()
        except Exception as exc:  # a solver crash: retried once, then a failed solve
            errors.append(f"{type(exc).__name__}: {exc}".splitlines()[0])
            continue
        status, msg = _status(sol.problemStatus)
        if errors:
            msg = "; ".join(filter(None, [msg, f"retried with LDL after {errors[0]}"]))
        return status, msg, time.perf_counter() - t0
    return (SolveStatus.FAILURE, f"{errors[0]}; retry with LDL: {errors[1]}",
            time.perf_counter() - t0)


def box_corners(half_widths) -> np.ndarray:
    """Corners of a symmetric box, one of each +- pair: (4, 3)."""
    h = np.asarray(half_widths, float)
    signs = [s for s in itertools.product((1.0, -1.0), repeat=len(h)) if s[0] > 0]
    return np.array(signs) * h


def solve_c2(A_s, B_s, p_index, alpha, box_s, bound=None, margin=1e-6,
             first: dict | None = None) -> LmiResult:
    """C.2 in scaled units (Boyd et al. 1994, sec. 5.1, 7.2.1, 7.2.3).

    Parameters
    ----------
    A_s : (n, 3, 3) array
        Scaled ``A`` at the ``n`` corners of the parameter box [-].
    B_s : (3, 3) or (n, 3, 3) array
        Scaled input matrix, common or per corner [-].
    p_index : (n,) int array
        For each corner, which end of the scheduled parameter it sits at (0: p_min,
        1: p_max), i.e. which ``W_i`` it uses.
    alpha : float
        Required decay rate [1/s].
    box_s : (m, 3) array
        Corners of the velocity-error box (one of each +- pair), scaled [-].
    bound : float, optional
        Input bound ``f`` on ``|K z|`` over the ellipsoid [-]; None: minimize it.
    margin : float
        Strictness ``m`` of the vertex LMIs [-].

    Returns
    -------
    LmiResult
        Status, ``Y``, ``W`` (2, 3, 3) and the bound achieved; ``Y`` is None when the
        solver found no point. The caller rechecks it in SI
        (:func:`pfctl.design.synthesis.recheck_c2`).
    """
    import picos

    prob = picos.Problem()
    Y, W = _c2_vertices(prob, A_s, B_s, p_index, alpha, margin)
    t = _box_and_bound(prob, Y, W, box_s, bound)
    status, msg, secs = _solve(prob, first)
    return _c2_result(status, msg, secs, Y, W, t, bound)


def _c2_vertices(prob, A_s, B_s, p_index, alpha, strictness):
    """C.2's vertex LMIs ``<= -strictness I`` (a number or a picos variable); ``(Y, W)``."""
    import picos

    Y = picos.SymmetricVariable("Y", 3)
    W = [picos.RealVariable(f"W{i}", (3, 3)) for i in range(2)]
    B_s = np.asarray(B_s, float)
    I3 = np.eye(3)
    for j, Aj in enumerate(A_s):
        Ac = picos.Constant(f"A{j}", np.asarray(Aj))
        Bc = picos.Constant(f"B{j}", B_s[j] if B_s.ndim == 3 else B_s)
        Wi = W[int(p_index[j])]
        prob.add_constraint(Ac * Y + Y * Ac.T + Bc * Wi + Wi.T * Bc.T + 2.0 * alpha * Y
                            << -strictness * I3)
    return Y, W


def _c2_descriptor_vertices(prob, E_s, D_s, p_index, alpha, strictness):
    """The descriptor vertex LMIs ``<= -strictness I``; ``(Y, W, X3, X4)``."""
    import picos

    Y = picos.SymmetricVariable("Y", 3)
    W = [picos.RealVariable(f"W{i}", (3, 3)) for i in range(2)]
    X3 = [picos.RealVariable(f"X3_{i}", (3, 3)) for i in range(2)]
    X4 = [picos.RealVariable(f"X4_{i}", (3, 3)) for i in range(2)]
    for j, (Ej, Dj) in enumerate(zip(E_s, D_s)):
        i = int(p_index[j])
        Ec = picos.Constant(f"E{j}", np.asarray(Ej))
        Gc = picos.Constant(f"G{j}", np.asarray(-Dj + alpha * Ej))
        lower = Gc * Y + W[i] - Ec * X3[i]
        L = (X3[i] & X4[i]) // (lower & (-Ec * X4[i]))
        prob.add_constraint(L + L.T << -strictness * np.eye(6))
    return Y, W, X3, X4


@dataclass(frozen=True)
class MarginResult:
    """Largest strictness ``s`` of C.2's vertex LMIs at a decay rate (box and input bound
    held): C.2 with margin ``m`` is feasible at ``alpha`` iff ``s(alpha) >= m``."""

    status: SolveStatus
    s: float | None
    seconds: float
    message: str = ""
    slope: float | None = None
    """``ds/dalpha`` at ``alpha`` [s]: :func:`margin_slope` of the vertex LMIs' duals (the
    envelope theorem); None when the solve gave no multipliers."""


def margin_slope(duals, dH) -> float | None:
    """``ds/dalpha = -sum_j <Z_j, dH_j/dalpha>`` [s] of ``s(alpha) = max s`` subject to
    ``H_j(alpha) <= -s I`` (docs/theory.md sec. 5.4): ``Z_j >= 0`` the optimal multipliers
    of the vertex LMIs (``sum_j trace Z_j = 1``, stationarity in ``s``), ``dH_j`` the
    derivative of the vertex matrix in ``alpha`` at the solution (``2 Y`` in standard form).
    Exact where the solution is unique; the search uses it only to place trials, never as a
    certificate. None when a multiplier is missing or not finite."""
    if any(Z is None for Z in duals):
        return None
    v = -sum(float(np.sum(np.asarray(Z, float) * np.asarray(D, float)))
             for Z, D in zip(duals, dH))
    return v if np.isfinite(v) else None


def c2_margin(A_s, B_s, p_index, alpha, box_s, bound, E_s=None, D_s=None) -> MarginResult:
    """``s(alpha) = max s`` over C.2 (standard form, or descriptor form when ``E_s, D_s``
    are given) with its vertex LMIs ``<= -s I`` and the box and input bound ``bound`` [-].

    ``s`` is bounded (the input bound caps ``W`` by ``Y``, the box keeps ``Y`` away from
    0) and decreasing in ``alpha``; its root ``s = margin`` is the largest decay rate, which
    :func:`pfctl.design.synthesis._max_decay` finds by root finding.
    """
    import picos

    prob = picos.Problem()
    s = picos.RealVariable("s")
    if E_s is None:
        Y, W = _c2_vertices(prob, A_s, B_s, p_index, alpha, s)
    else:
        Y, W, _, _ = _c2_descriptor_vertices(prob, E_s, D_s, p_index, alpha, s)
    vertex = list(prob.constraints.values())  # the vertex LMIs, in corner order
    _box_and_bound(prob, Y, W, box_s, bound)
    prob.set_objective("max", s)
    status, msg, secs = _solve(prob)
    if s.value is None or status != SolveStatus.FEASIBLE:
        return MarginResult(status, None, secs, msg)
    Yv = np.array(Y.value, float)
    if E_s is None:
        dH = [2.0 * Yv] * len(vertex)
    else:  # d/dalpha of He([[X3, X4], [(-D + alpha E) Y + W - E X3, -E X4]])
        Z3 = np.zeros((3, 3))
        dH = [np.block([[Z3, (Ej @ Yv).T], [Ej @ Yv, Z3]]) for Ej in np.asarray(E_s, float)]
    duals = [None if c.dual is None else np.array(c.dual, float) for c in vertex]
    return MarginResult(status, float(s.value), secs, msg, slope=margin_slope(duals, dH))


def solve_c2_descriptor(E_s, D_s, p_index, alpha, box_s, bound=None,
                        margin=1e-6, first: dict | None = None) -> LmiResult:
    """C.2 in descriptor form (uncertain inertia), scaled units with input matrix I.

    ``E_j z' = (-D_j + K) z`` at every corner ``j``; with ``X1 = Y`` common and slack
    ``X3_i, X4_i`` per end of the scheduled parameter (docs/theory.md sec. 5.8)::

        He([[X3_i, X4_i], [(-D_j + alpha E_j) Y + W_i - E_j X3_i, -E_j X4_i]]) <= -m I

    affine in ``(E_j, D_j)``, so the corners cover the box; it implies
    ``F Y + Y F^T + 2 alpha Y < 0`` for ``F = E^-1 (-D + K)`` at every point of it.
    """
    import picos

    prob = picos.Problem()
    Y, W, X3, X4 = _c2_descriptor_vertices(prob, E_s, D_s, p_index, alpha, margin)
    t = _box_and_bound(prob, Y, W, box_s, bound)
    status, msg, secs = _solve(prob, first)
    res = _c2_result(status, msg, secs, Y, W, t, bound)
    if res.Y is None:
        return res
    return replace(res, X3=np.stack([np.array(x.value, float) for x in X3]),
                   X4=np.stack([np.array(x.value, float) for x in X4]))


def _box_and_bound(prob, Y, W, box_s, bound):
    """Box inside the ellipsoid ``E(Y)`` and ``|K z| <= f`` on it; returns ``t = f^2``."""
    import picos

    I3 = np.eye(3)
    for c in box_s:
        cc = picos.Constant(np.asarray(c).reshape(3, 1))
        prob.add_constraint(((picos.Constant(1.0) & cc.T) // (cc & Y)) >> 0)
    if bound is None:
        t = picos.RealVariable("t")
        for Wi in W:
            prob.add_constraint(((Y & Wi.T) // (Wi & t * I3)) >> 0)
        prob.set_objective("min", t)
        return t
    for Wi in W:
        prob.add_constraint(((Y & Wi.T) // (Wi & float(bound) ** 2 * I3)) >> 0)
    prob.set_objective("min", picos.trace(Y))
    return None


def _c2_result(status, msg, secs, Y, W, t, bound) -> LmiResult:
    if Y.value is None:
        return LmiResult(status, None, None, None, secs, message=msg)
    Yv = np.array(Y.value, dtype=float)
    Wv = np.stack([np.array(Wi.value, dtype=float) for Wi in W])
    f = float(np.sqrt(max(float(t.value), 0.0))) if bound is None else float(bound)
    return LmiResult(status, 0.5 * (Yv + Yv.T), Wv, f, secs, message=msg)


@dataclass(frozen=True)
class KzResult:
    status: SolveStatus
    Kz: np.ndarray | None
    seconds: float
    message: str = ""
    """The solver's own text when it failed or reported a status outside the enum."""

    @property
    def reason(self) -> str:
        return f"{self.status}: {self.message}" if self.message else str(self.status)


def solve_c3(PF: np.ndarray, b1: float, b2: float, b3: float, mu: float,
             margin=1e-6) -> KzResult:
    """Smallest-trace ``Kz`` with C.3 at every corner; ``PF`` is (n, 3, 3) in SI."""
    import picos

    c = np.sqrt(1.0 + b2**2)
    G = c * mu * PF
    s = max(float(np.max([np.linalg.norm(g, 2) ** 2 for g in G])) + b3**2, 1.0) / b1
    prob = picos.Problem()
    Kt = picos.SymmetricVariable("Kt", 3)
    I3 = np.eye(3)
    for j, g in enumerate(G):
        Gc = picos.Constant(f"G{j}", g / np.sqrt(s))
        prob.add_constraint(((b1 * Kt - (b3**2 / s) * I3) & Gc) // (Gc.T & I3)
                            >> margin * np.eye(6))
    prob.add_constraint(Kt >> 0)
    prob.set_objective("min", picos.trace(Kt))
    status, msg, secs = _solve(prob)
    if Kt.value is None:
        return KzResult(status, None, secs, msg)
    K = np.array(Kt.value, dtype=float)
    return KzResult(status, s * 0.5 * (K + K.T), secs, msg)


@dataclass(frozen=True)
class KzDescriptorResult:
    status: SolveStatus
    Kz: np.ndarray | None
    Lam: np.ndarray | None
    """Finsler multiplier (9, 3) in the scaled coordinates of :func:`solve_c3_descriptor`."""
    a: float
    """Scale of the x block (see :func:`descriptor_c3_matrix`)."""
    seconds: float
    message: str = ""

    @property
    def reason(self) -> str:
        return f"{self.status}: {self.message}" if self.message else str(self.status)


def solve_c3_descriptor(P, G, M, S, R, b1, b2, b3, mu, margin=1e-6) -> KzDescriptorResult:
    """Smallest-trace ``Kz`` with C.3 on the whole box when the inertia is uncertain.

    ``F(theta) = M(q)^-1 G(theta)`` with ``G = -D + B_u K`` affine in theta, so C.3 at the
    corners does not cover the box. With ``w = F v``, i.e. ``M w = G v``, C.3 is a quadratic
    form in ``(x, v, w)`` on that subspace and Finsler's lemma with one multiplier ``Lam``
    for all corners gives an LMI affine in ``(M, G)``. Scaled by the congruence
    ``diag(a S, S, S)`` and the row scale ``R``; ``P``, ``G`` (n, 3, 3), ``M`` (n, 3, 3) in SI.
    """
    import picos

    c = np.sqrt(1.0 + b2**2)
    P_s = S @ P @ S
    G_s = R @ G @ S
    E_s = R @ M @ S
    S2 = S @ S
    a = 1.0 / (c * mu * np.linalg.norm(P_s, 2))
    prob = picos.Problem()
    Kt = picos.SymmetricVariable("Kt", 3)
    Lam = picos.RealVariable("Lam", (9, 3))
    Z = np.zeros((3, 3))
    for j in range(len(G_s)):
        Q = picos.Constant(f"Q{j}", np.block([[-a**2 * b3**2 * S2, Z, a * c * mu * P_s],
                                              [Z, S2, Z], [a * c * mu * P_s, Z, Z]]))
        Bj = picos.Constant(f"B{j}", np.hstack([Z, -G_s[j], E_s[j]]))
        KtBig = (b1 * Kt & picos.Constant(np.zeros((3, 6)))) // picos.Constant(
            np.zeros((6, 9)))
        L = Lam * Bj
        prob.add_constraint(Q + KtBig + L + L.T >> margin * np.eye(9))
    prob.add_constraint(Kt >> 0)
    Si2 = np.linalg.inv(S2)
    prob.set_objective("min", picos.trace(picos.Constant(Si2) * Kt))
    status, msg, secs = _solve(prob)
    if Kt.value is None or Lam.value is None:
        return KzDescriptorResult(status, None, None, a, secs, msg)
    K = np.array(Kt.value, dtype=float)
    K = 0.5 * (K + K.T)
    Si = np.linalg.inv(S)
    Kz = Si @ K @ Si / a**2
    return KzDescriptorResult(status, 0.5 * (Kz + Kz.T), np.array(Lam.value, float), a, secs,
                              msg)


def _vertex_lyapunov(prob, X, A_list, decay: float, upper, rhs) -> None:
    """The constraints both common-Lyapunov problems share, added to ``prob``:
    ``I <= X <= upper I`` and ``A_j^T X + X A_j + 2 decay X <= -rhs I`` at every vertex
    (``upper``, ``rhs``: a number or a scalar picos variable)."""
    import picos

    eye = np.eye(X.shape[0])
    prob.add_constraint(X >> eye)
    prob.add_constraint(X << upper * eye)
    for j, Aj in enumerate(A_list):
        Ac = picos.Constant(f"A{j}", np.asarray(Aj, float))
        prob.add_constraint(Ac.T * X + X * Ac + 2.0 * decay * X << -rhs * eye)


def solve_common_lyapunov(A_list, decay: float, margin: float = 1e-9):
    """A common quadratic Lyapunov matrix of the matrices ``A_list`` (scaled, one square
    matrix per vertex): ``X >= I``, ``A_j^T X + X A_j + 2 decay X <= -margin I`` for every
    ``j``, minimizing ``t`` with ``X <= t I`` (the condition number of ``X``). Returns
    ``(status, X or None, seconds)``; the caller rechecks ``X`` (docs/theory.md sec. 6.9,
    :func:`pfctl.design.lag.velocity_margin`)."""
    import picos

    n = np.asarray(A_list[0]).shape[0]
    prob = picos.Problem()
    X = picos.SymmetricVariable("X", n)
    t = picos.RealVariable("t")
    _vertex_lyapunov(prob, X, A_list, decay, upper=t, rhs=margin)
    prob.set_objective("min", t)
    status, _, secs = _solve(prob)
    if X.value is None or status != SolveStatus.FEASIBLE:
        return status, None, secs
    return status, np.array(X.value, float), secs


def common_lyapunov_margin(A_list, decay: float, cond_max: float = 1e3):
    """The margin of :func:`solve_common_lyapunov`'s LMI, for root finding in a parameter:
    the largest ``s`` with ``A_j^T X + X A_j + 2 decay X <= -s I`` at every ``j`` over
    ``I <= X <= cond_max I``.

    ``X >= I`` keeps ``X`` away from 0, so ``s`` is continuous in the matrices and
    negative with a size (not ``-0``) where no such ``X`` exists; ``s > 0`` iff a common
    ``X`` with the decay and condition number at most ``cond_max`` exists (then
    :func:`solve_common_lyapunov` is feasible; near its boundary on the shipped designs
    its ``X`` has condition 36, so the cap does not bind there). Returns
    ``(status, s or None, X or None, seconds)``; the caller rechecks any ``X``."""
    import picos

    n = np.asarray(A_list[0]).shape[0]
    prob = picos.Problem()
    X = picos.SymmetricVariable("X", n)
    s = picos.RealVariable("s")
    _vertex_lyapunov(prob, X, A_list, decay, upper=float(cond_max), rhs=s)
    prob.set_objective("max", s)
    status, _, secs = _solve(prob)
    if s.value is None or X.value is None or status != SolveStatus.FEASIBLE:
        return status, None, None, secs
    return status, float(s.value), np.array(X.value, float), secs
