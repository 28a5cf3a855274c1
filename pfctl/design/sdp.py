"""Small semidefinite programs built in numpy and solved by CVXOPT's ``conelp`` directly.

The design's hot LMIs (:mod:`pfctl.design.lmi_direct`) are written here as affine matrix
expressions, ``const + sum_v x_v coef_v``, and handed to CVXOPT without a modelling layer
(picos costs ~80 ms to import and ~20 ms to build and convert each problem; CVXOPT's own
solve of these problems takes ~10 ms). The picos formulations of :mod:`pfctl.design.lmi`
stay the reference: ``tests/test_lmi_direct.py`` solves both on the shipped configs.

CVXOPT's cone LP is ``min c^T x`` s.t. ``h - G x`` in the cone; an LMI ``E(x) >= 0``
(``E = const + sum_v x_v coef_v`` symmetric, n x n) is the PSD block ``h = vec(const)``,
``G = -[vec(coef_v)]`` with ``vec`` column-major. The solver settings are those picos
passes (tolerances ``1e-8``, ``kktreg = 1e-9``, :data:`pfctl.design.lmi.MAX_ITERATIONS`),
and so is its KKT strategy: CHOL first, LDL when CHOL raises ``ValueError`` or ends with
status ``unknown``; when that raises, one retry with :data:`pfctl.design.lmi.RETRY_OPTIONS`
and then the status ``solver failure`` (never an exception). No I/O.
"""

from __future__ import annotations

import time

import numpy as np

from . import lmi

TOLERANCES = {"feastol": 1e-8, "abstol": 1e-8, "reltol": 1e-8, "kktreg": 1e-9}
"""CVXOPT options as picos sets them (its defaults for these problems) [-]."""


class Affine:
    """``const + sum_v x_v coef[v]``: ``const`` (r, c), ``coef`` (nv, r, c); ``nv`` grows
    as variables are added to the program (shorter ``coef`` are zero-padded)."""

    __slots__ = ("const", "coef")
    __array_ufunc__ = None  # ``ndarray @ Affine`` and ``ndarray - Affine`` come here

    def __init__(self, const, coef):
        self.const = np.asarray(const, float)
        self.coef = np.asarray(coef, float)

    @staticmethod
    def of(x, like: Affine) -> Affine:
        if isinstance(x, Affine):
            return x
        const = np.broadcast_to(np.asarray(x, float), like.const.shape)
        return Affine(const, np.zeros((0,) + const.shape))

    @property
    def shape(self):
        return self.const.shape

    def __add__(self, o):
        o = Affine.of(o, self)
        n = max(len(self.coef), len(o.coef))
        return Affine(self.const + o.const, _pad(self.coef, n) + _pad(o.coef, n))

    __radd__ = __add__

    def __neg__(self):
        return Affine(-self.const, -self.coef)

    def __sub__(self, o):
        return self + (-Affine.of(o, self))

    def __rsub__(self, o):
        return Affine.of(o, self) - self

    def __mul__(self, a: float):
        a = float(a)
        return Affine(a * self.const, a * self.coef)

    __rmul__ = __mul__

    def __rmatmul__(self, A):  # A @ E
        A = np.asarray(A, float)
        return Affine(A @ self.const, np.einsum("ij,vjk->vik", A, self.coef))

    def __matmul__(self, A):  # E @ A
        A = np.asarray(A, float)
        return Affine(self.const @ A, np.einsum("vij,jk->vik", self.coef, A))

    @property
    def T(self) -> Affine:
        return Affine(self.const.T, self.coef.transpose(0, 2, 1))

    def times_eye(self, n: int) -> Affine:
        """``e I_n`` for a scalar (1 x 1) expression ``e``."""
        eye = np.eye(n)
        return Affine(self.const[0, 0] * eye, self.coef[:, 0, 0, None, None] * eye)

    def trace(self) -> Affine:
        """The trace, a 1 x 1 expression."""
        return Affine(np.trace(self.const).reshape(1, 1),
                      np.trace(self.coef, axis1=1, axis2=2).reshape(-1, 1, 1))

    def value(self, x) -> np.ndarray:
        """The expression at the solution ``x`` (nv,)."""
        x = np.asarray(x, float)
        return self.const + np.einsum("v,vij->ij", x[:len(self.coef)], self.coef)


def _pad(coef, n):
    if len(coef) == n:
        return coef
    return np.concatenate([coef, np.zeros((n - len(coef),) + coef.shape[1:])])


def block(rows) -> Affine:
    """A block matrix of :class:`Affine` and constant blocks (each row a list)."""
    exprs = [e for row in rows for e in row if isinstance(e, Affine)]
    n = max(len(e.coef) for e in exprs)

    def parts(e):
        if isinstance(e, Affine):
            return e.const, _pad(e.coef, n)
        c = np.asarray(e, float)
        return c, np.zeros((n,) + c.shape)

    P = [[parts(e) for e in row] for row in rows]
    const = np.block([[c for c, _ in row] for row in P])
    coef = np.concatenate([np.concatenate([k for _, k in row], axis=2) for row in P], axis=1)
    return Affine(const, coef)


class Program:
    """Variables, LMIs ``E >= 0`` and a linear objective ``min c^T x``."""

    def __init__(self):
        self.nv = 0
        self.lmis: list[Affine] = []

    def _new(self, basis: np.ndarray) -> Affine:
        k = len(basis)
        coef = np.zeros((self.nv + k,) + basis.shape[1:])
        coef[self.nv:] = basis
        self.nv += k
        return Affine(np.zeros(basis.shape[1:]), coef)

    def symmetric(self, n: int) -> Affine:
        """A symmetric n x n variable in picos's isometric vectorization: entries
        ``(r, c)``, ``r <= c``, column by column, the off-diagonal ones scaled by
        ``1/sqrt(2)`` (the same numbers in ``G`` as picos's, so the same solve)."""
        basis = []
        for c in range(n):
            for r in range(c + 1):
                E = np.zeros((n, n))
                E[r, c] = E[c, r] = 1.0 if r == c else 1 / 2**0.5
                basis.append(E)
        return self._new(np.array(basis))

    def real(self, r: int, c: int = 1) -> Affine:
        """An r x c variable, entries column by column."""
        basis = np.zeros((r * c, r, c))
        for k in range(r * c):
            basis[k, k % r, k // r] = 1.0
        return self._new(basis)

    def psd(self, E: Affine) -> None:
        """``E >= 0`` (E symmetric by construction)."""
        self.lmis.append(E)

    def objective(self, E: Affine) -> np.ndarray:
        """``c`` of ``min E`` for a scalar (1 x 1) expression ``E``."""
        c = np.zeros(self.nv)
        c[:len(E.coef)] = E.coef[:, 0, 0]
        return c

    def cone(self):
        """``(G (m, nv), h (m,), dims)`` of CVXOPT's ``conelp``."""
        G, h = [], []
        for E in self.lmis:
            n = E.shape[0]
            coef = _pad(E.coef, self.nv)
            G.append(-coef.transpose(0, 2, 1).reshape(self.nv, n * n).T)
            h.append(E.const.T.ravel())
        return (np.vstack(G), np.concatenate(h),
                {"l": 0, "q": [], "s": [E.shape[0] for E in self.lmis]})

    def solve(self, c, first: dict | None = None):
        """``(status, message, x or None, seconds)``; see the module docstring."""
        G, h, dims = self.cone()
        return solve_cone(c, G, h, dims, first)

    def solve_duals(self, c, first: dict | None = None):
        """:meth:`solve` and the multipliers: ``(status, message, x or None, Z, seconds)``
        with ``Z`` one symmetric matrix per LMI, in order (None without a solution)."""
        G, h, dims = self.cone()
        status, msg, res, secs = _solve_cone(c, G, h, dims, first)
        x = _x(res)
        if x is None or res["z"] is None:
            return status, msg, x, None, secs
        return status, msg, x, _blocks(np.array(res["z"], float).ravel(), dims["s"]), secs


def _blocks(z, sizes) -> list[np.ndarray]:
    """CVXOPT's ``'s'`` part of a cone vector as symmetric matrices (each block stored
    column-major, ``n * n`` entries; the lower triangle is the one CVXOPT keeps)."""
    out, k = [], 0
    for n in sizes:
        Z = z[k:k + n * n].reshape(n, n, order="F")
        out.append(np.tril(Z) + np.tril(Z, -1).T)
        k += n * n
    return out


def sparse(G):
    """``G`` as a CVXOPT sparse matrix of its nonzeros (as picos passes it: a dense ``G``
    takes other rounding paths in CVXOPT's KKT solves)."""
    from cvxopt import spmatrix

    rows, cols = np.nonzero(G)
    return spmatrix(G[rows, cols].tolist(), rows.tolist(), cols.tolist(), G.shape, tc="d")


def _conelp(c, G, h, dims, opts: dict):
    """One attempt with picos's option names (``cvxopt_kktsolver``, ``cvxopt_kktreg``,
    ``max_iterations``):
    CHOL then LDL (on ``ValueError`` or status ``unknown``) unless a KKT solver is given."""
    from cvxopt import matrix, solvers

    options = dict(TOLERANCES, show_progress=False,
                   maxiters=int(opts.get("max_iterations") or lmi.MAX_ITERATIONS))
    if opts.get("cvxopt_kktreg") is not None:
        options["kktreg"] = opts["cvxopt_kktreg"]
    args = (matrix(np.asarray(c, float)), sparse(G), matrix(np.asarray(h, float)), dims)
    user = opts.get("cvxopt_kktsolver")
    if user:
        return solvers.conelp(*args, kktsolver=user, options=options)
    try:
        res = solvers.conelp(*args, kktsolver="chol", options=options)
        if res["status"] == "unknown":
            raise ValueError("status unknown with CHOL")
    except ValueError:
        res = solvers.conelp(*args, kktsolver="ldl", options=options)
    return res


_STATUS = {"optimal": lmi.SolveStatus.FEASIBLE,
           "primal infeasible": lmi.SolveStatus.INFEASIBLE,
           "dual infeasible": lmi.SolveStatus.UNBOUNDED}


def solve_cone(c, G, h, dims, first: dict | None = None):
    """Solve ``min c^T x``, ``h - G x`` in the cone ``dims``: ``(status, message, x or
    None, seconds)``. ``first``: options of the first try (the tests make it crash)."""
    status, msg, res, secs = _solve_cone(c, G, h, dims, first)
    return status, msg, _x(res), secs


def _x(res) -> np.ndarray | None:
    """The primal solution of CVXOPT's answer ``res`` (None: no answer or no solution)."""
    return None if res is None or res["x"] is None else np.array(res["x"], float).ravel()


def _solve_cone(c, G, h, dims, first: dict | None = None):
    """:func:`solve_cone` with CVXOPT's whole answer: ``(status, message, result dict or
    None, seconds)``."""
    t0 = time.perf_counter()
    errors = []
    for opts in (first or {}, {**(first or {}), **lmi.RETRY_OPTIONS}):
        try:
            res = _conelp(c, G, h, dims, opts)
        except Exception as exc:  # a solver crash: retried once, then a failed solve
            errors.append(f"{type(exc).__name__}: {exc}".splitlines()[0])
            continue
        status = _STATUS.get(res["status"], lmi.SolveStatus.UNKNOWN)
        msg = f"retried with LDL after {errors[0]}" if errors else ""
        return status, msg, res, time.perf_counter() - t0
    return (lmi.SolveStatus.FAILURE, f"{errors[0]}; retry with LDL: {errors[1]}", None,
            time.perf_counter() - t0)
