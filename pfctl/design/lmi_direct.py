"""The design's standard-form LMIs built in numpy and solved by CVXOPT directly.

The same problems as :mod:`pfctl.design.lmi` (its picos formulations are the reference,
with the derivations: docs/theory.md sec. 5, 6.9), written with
:mod:`pfctl.design.sdp` so that ``pfctl design`` neither imports picos nor pays its
problem building: :func:`c2_margin`, :func:`solve_c2`, :func:`solve_c3`,
:func:`solve_common_lyapunov`, :func:`common_lyapunov_margin`, with the same signatures
and result types. The descriptor forms (uncertain inertia) stay on picos. Every answer is
rechecked in SI by the caller, as before. ``tests/test_lmi_direct.py`` solves both forms
on the shipped configs and compares them to solver tolerance (and a mutated direct form
must differ).
"""

from __future__ import annotations

import numpy as np

from .lmi import KzResult, LmiResult, MarginResult, SolveStatus, margin_slope
from .sdp import Affine, Program, block

SOLVER = "cvxopt"
"""design.h5's ``solver`` of a design solved here (no modelling layer)."""


def _strict(E: Affine, strictness) -> Affine:
    """``-E - strictness I`` (``>= 0`` says ``E <= -strictness I``); ``strictness`` a
    number or a scalar (1 x 1) expression."""
    n = E.shape[0]
    if isinstance(strictness, Affine):
        return -E - strictness.times_eye(n)
    return -E - float(strictness) * np.eye(n)


def _c2_vertices(prob: Program, Y, W, A_s, B_s, p_index, alpha, strictness):
    """``A_j Y + Y A_j^T + B W_i + W_i^T B^T + 2 alpha Y <= -strictness I`` at every corner
    (``strictness``: a number or a scalar variable)."""
    B_s = np.asarray(B_s, float)
    for j, Aj in enumerate(A_s):
        Aj = np.asarray(Aj, float)
        Bj = B_s[j] if B_s.ndim == 3 else B_s
        Wi = W[int(p_index[j])]
        E = Aj @ Y + Y @ Aj.T + Bj @ Wi + Wi.T @ Bj.T + 2.0 * alpha * Y
        prob.psd(_strict(E, strictness))


def _box_and_bound(prob: Program, Y, W, box_s, bound):
    """Box inside ``E(Y)`` and ``|K z| <= f`` on it (:func:`pfctl.design.lmi._box_and_bound`);
    returns ``(objective, t)``: min ``t = f^2`` when ``bound`` is None, else min trace ``Y``
    and ``t = None``."""
    for c in box_s:
        cc = np.asarray(c, float).reshape(3, 1)
        prob.psd(block([[np.ones((1, 1)), cc.T], [cc, Y]]))
    if bound is None:
        t = prob.real(1)
        for Wi in W:
            prob.psd(block([[Y, Wi.T], [Wi, t.times_eye(3)]]))
        return t, t
    for Wi in W:
        prob.psd(block([[Y, Wi.T], [Wi, float(bound) ** 2 * np.eye(3)]]))
    return Y.trace(), None


def _result(status, msg, secs, x, Y, W, t, bound) -> LmiResult:
    if x is None:
        return LmiResult(status, None, None, None, secs, message=msg)
    Yv = Y.value(x)
    Wv = np.stack([Wi.value(x) for Wi in W])
    f = float(np.sqrt(max(float(t.value(x)[0, 0]), 0.0))) if bound is None else float(bound)
    return LmiResult(status, 0.5 * (Yv + Yv.T), Wv, f, secs, message=msg)


def solve_c2(A_s, B_s, p_index, alpha, box_s, bound=None, margin=1e-6,
             first: dict | None = None) -> LmiResult:
    """:func:`pfctl.design.lmi.solve_c2` (standard form), solved directly."""
    prob = Program()  # the variables in picos's order (the same G, the same solve)
    W0 = prob.real(3, 3)
    Y = prob.symmetric(3)
    W = [W0, prob.real(3, 3)]
    _c2_vertices(prob, Y, W, A_s, B_s, p_index, alpha, float(margin))
    obj, t = _box_and_bound(prob, Y, W, box_s, bound)
    status, msg, x, secs = prob.solve(prob.objective(obj), first)
    return _result(status, msg, secs, x, Y, W, t, bound)


def c2_margin(A_s, B_s, p_index, alpha, box_s, bound,
              first: dict | None = None) -> MarginResult:
    """:func:`pfctl.design.lmi.c2_margin` (standard form), solved directly: the largest
    ``s`` with C.2's vertex LMIs ``<= -s I``, the box and the input bound ``bound``."""
    prob = Program()  # the variables in picos's order (the same G, the same solve)
    W0 = prob.real(3, 3)
    Y = prob.symmetric(3)
    s = prob.real(1)
    W = [W0, prob.real(3, 3)]
    _c2_vertices(prob, Y, W, A_s, B_s, p_index, alpha, s)
    n = len(prob.lmis)  # the vertex LMIs come first
    _box_and_bound(prob, Y, W, box_s, bound)
    status, msg, x, Z, secs = prob.solve_duals(prob.objective(-1.0 * s), first)
    if x is None or status != SolveStatus.FEASIBLE:
        return MarginResult(status, None, secs, msg)
    dH = [2.0 * Y.value(x)] * n  # d/dalpha of the vertex matrix A Y + ... + 2 alpha Y
    slope = None if Z is None else margin_slope(Z[:n], dH)
    return MarginResult(status, float(s.value(x)[0, 0]), secs, msg, slope=slope)


def solve_c3(PF: np.ndarray, b1: float, b2: float, b3: float, mu: float,
             margin=1e-6) -> KzResult:
    """:func:`pfctl.design.lmi.solve_c3`, solved directly: smallest-trace ``Kz`` with C.3
    at every corner (the scale ``s`` taken out by congruence)."""
    c = np.sqrt(1.0 + b2**2)
    G = c * mu * PF
    s = max(float(np.max([np.linalg.norm(g, 2) ** 2 for g in G])) + b3**2, 1.0) / b1
    prob = Program()
    Kt = prob.symmetric(3)
    I3 = np.eye(3)
    for g in G:
        Gc = g / np.sqrt(s)
        prob.psd(block([[b1 * Kt - (b3**2 / s) * I3, Gc], [Gc.T, I3]]) - margin * np.eye(6))
    prob.psd(Kt)
    status, msg, x, secs = prob.solve(prob.objective(Kt.trace()))
    if x is None:
        return KzResult(status, None, secs, msg)
    K = Kt.value(x)
    return KzResult(status, s * 0.5 * (K + K.T), secs, msg)


def _vertex_lyapunov(prob: Program, X, A_list, decay: float, upper, rhs) -> None:
    """``I <= X <= upper I`` and ``A_j^T X + X A_j + 2 decay X <= -rhs I`` at every vertex
    (:func:`pfctl.design.lmi._vertex_lyapunov`; ``upper``, ``rhs``: a number or a scalar
    expression)."""
    n = X.shape[0]
    eye = np.eye(n)
    prob.psd(X - eye)
    prob.psd(_upper(X, upper))
    for Aj in A_list:
        Aj = np.asarray(Aj, float)
        prob.psd(_strict(Aj.T @ X + X @ Aj + 2.0 * decay * X, rhs))


def _upper(X, upper) -> Affine:
    """``upper I - X`` (``>= 0``)."""
    n = X.shape[0]
    if isinstance(upper, Affine):
        return upper.times_eye(n) - X
    return float(upper) * np.eye(n) - X


def solve_common_lyapunov(A_list, decay: float, margin: float = 1e-9):
    """:func:`pfctl.design.lmi.solve_common_lyapunov`, solved directly: ``X >= I`` with
    the vertex decay LMIs ``<= -margin I``, minimizing ``t`` with ``X <= t I``. Returns
    ``(status, X or None, seconds)``."""
    n = np.asarray(A_list[0]).shape[0]
    prob = Program()
    X = prob.symmetric(n)
    t = prob.real(1)
    _vertex_lyapunov(prob, X, A_list, decay, upper=t, rhs=float(margin))
    status, _, x, secs = prob.solve(prob.objective(t))
    if x is None or status != SolveStatus.FEASIBLE:
        return status, None, secs
    return status, X.value(x), secs


def common_lyapunov_margin(A_list, decay: float, cond_max: float = 1e3):
    """:func:`pfctl.design.lmi.common_lyapunov_margin`, solved directly: the largest
    ``s`` with ``A_j^T X + X A_j + 2 decay X <= -s I`` over ``I <= X <= cond_max I``.
    Returns ``(status, s or None, X or None, seconds)``."""
    n = np.asarray(A_list[0]).shape[0]
    prob = Program()
    X = prob.symmetric(n)
    s = prob.real(1)
    _vertex_lyapunov(prob, X, A_list, decay, upper=float(cond_max), rhs=s)
    status, _, x, secs = prob.solve(prob.objective(-1.0 * s))
    if x is None or status != SolveStatus.FEASIBLE:
        return status, None, None, secs
    return status, float(s.value(x)[0, 0]), X.value(x), secs
