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
from dataclasses import dataclass

import numpy as np

SOLVER = "cvxopt"


@dataclass(frozen=True)
class LmiResult:
    status: str
    """``optimal``/``feasible`` or the solver's problem status."""
    Y: np.ndarray | None
    W: np.ndarray | None
    """(2, 3, 3) scaled gains at p_min, p_max."""
    bound: float | None
    """Input bound f achieved [-]."""
    seconds: float


def _solve(prob):
    import picos  # noqa: F401  (imported lazily by callers)

    prob.options.solver = SOLVER
    prob.options.verbosity = 0
    prob.options.primals = None
    t0 = time.perf_counter()
    try:
        sol = prob.solve()
        status = sol.problemStatus
    except Exception as exc:  # a solver crash is an infeasible/failed solve, with its text
        return f"solver failure: {type(exc).__name__}: {exc}".splitlines()[0], \
            time.perf_counter() - t0
    return str(status), time.perf_counter() - t0


def box_corners(half_widths) -> np.ndarray:
    """Corners of a symmetric box, one of each +- pair: (4, 3)."""
    h = np.asarray(half_widths, float)
    signs = [s for s in itertools.product((1.0, -1.0), repeat=len(h)) if s[0] > 0]
    return np.array(signs) * h


def solve_c2(A_s, B_s, p_index, alpha, box_s, bound=None, margin=1e-6) -> LmiResult:
    """C.2 in scaled units. ``bound=None`` minimizes the input bound (returned)."""
    import picos

    prob = picos.Problem()
    Y = picos.SymmetricVariable("Y", 3)
    W = [picos.RealVariable(f"W{i}", (3, 3)) for i in range(2)]
    Bc = picos.Constant("B", np.asarray(B_s))
    I3 = np.eye(3)
    for j, Aj in enumerate(A_s):
        Ac = picos.Constant(f"A{j}", np.asarray(Aj))
        Wi = W[int(p_index[j])]
        prob.add_constraint(Ac * Y + Y * Ac.T + Bc * Wi + Wi.T * Bc.T + 2.0 * alpha * Y
                            << -margin * I3)
    for c in box_s:
        cc = picos.Constant(np.asarray(c).reshape(3, 1))
        prob.add_constraint(((picos.Constant(1.0) & cc.T) // (cc & Y)) >> 0)
    if bound is None:
        t = picos.RealVariable("t")
        for Wi in W:
            prob.add_constraint(((Y & Wi.T) // (Wi & t * I3)) >> 0)
        prob.set_objective("min", t)
    else:
        for Wi in W:
            prob.add_constraint(((Y & Wi.T) // (Wi & float(bound) ** 2 * I3)) >> 0)
        prob.set_objective("min", picos.trace(Y))
    status, secs = _solve(prob)
    if Y.value is None:
        return LmiResult(status, None, None, None, secs)
    Yv = np.array(Y.value, dtype=float)
    Wv = np.stack([np.array(Wi.value, dtype=float) for Wi in W])
    f = float(np.sqrt(max(float(t.value), 0.0))) if bound is None else float(bound)
    return LmiResult(status, 0.5 * (Yv + Yv.T), Wv, f, secs)


@dataclass(frozen=True)
class KzResult:
    status: str
    Kz: np.ndarray | None
    seconds: float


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
    status, secs = _solve(prob)
    if Kt.value is None:
        return KzResult(status, None, secs)
    K = np.array(Kt.value, dtype=float)
    return KzResult(status, s * 0.5 * (K + K.T), secs)
