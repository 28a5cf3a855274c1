"""The closed loop of plant, actuators and controller: the vectorized reference.

State ``X = [x, y, psi, u, v, r, s, n_1 .. n_n, xi_1 .. xi_m, q_hat, V_hat, theta_c]``:
``eta`` in NED [m, m, rad], ``nu`` relative to the water [m/s, m/s, rad/s], the target's
arc length ``s`` [m], the propeller shaft speeds [rpm] when the thrusters have time
constants (``n_dot = (n_cmd - n)/T``, ``n_cmd`` the shaft speed of the allocated thrust,
thrust ``f = K |n| n``, as Fossen's supply vessel; docs/theory.md sec. 2.3), the ILOS +
PID baseline's states ``xi``, the current observer's ``q_hat`` [m] and ``V_hat`` [m/s]
(law ``feedforward_current``, :mod:`pfctl.current`) and, for a turning current, its
direction ``theta_c`` [rad] (a plant state: ``V_c = |V_c| (cos, sin) theta_c``). The
errors ``s1, y1, psi_f`` are computed from ``eta`` and the path point at ``s``,
never integrated.

Kinematics ``eta_dot = R(psi) nu + V_c`` (constant current ``V_c`` in NED); plant either the
controller's model ``M nu' + D(u) nu = tau`` or the truth model
``M_t nu' + C(nu) nu + D_t nu = tau`` of :class:`pfctl.vessel.TruthPlant`
(:func:`pfctl.gnc.coriolis`). No integration here (see :mod:`pfctl.simulate`).

One implementation for one state and for many: :meth:`ClosedLoop.evaluate` and
:meth:`ClosedLoop.rhs` take ``X`` of shape ``(n_states,)`` or ``(k, n_states)``. The plant
parameters that differ between scenarios of a study (the truth plant's scale errors, the
current) are :class:`PlantRows` with a leading row axis: one row (broadcast over every
state) for a single run, one row per scenario for a batch (:meth:`ClosedLoop.for_rows`,
:meth:`ClosedLoop.take`). The stages, in order: path errors and guidance pair
(:meth:`pfctl.control.Controller.command`), law, actuators/allocation (:meth:`actuate`),
plant (:meth:`plant`), kinematics (:meth:`kinematics`), target motion (:meth:`s_rate`).

This is the reference. The single-run integrator uses its scalar copy :mod:`pfctl.kernel`
for the laws and plants that copy covers (``kernel.KERNEL_LAWS``); a change to the loop,
the laws (:mod:`pfctl.control`, :mod:`pfctl.guidance`), the paths, the plant or the
allocation needs the same change there, and ``tests/test_kernel.py`` fails (naming the
stage) until both agree. See CONTRIBUTING.md.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .control import Controller
from .gnc import coriolis
from .guidance import heading_branch, path_errors
from .paths import Path
from .vessel import TruthPlant, Vessel

if TYPE_CHECKING:  # the current law, the allocator and the baseline load where they are used
    from . import current as current_mod
    from .allocation import Allocator
    from .baseline import BaselineController

IX_ETA = slice(0, 3)
IX_NU = slice(3, 6)
IX_S = 6
IX_F = 7


@dataclass(frozen=True)
class Held:
    """What a sampled controller holds between updates: ``tau_cmd`` (3,) [N, N, N m], the
    target speed ``s_dot`` [m/s] and the baseline's ``xi_dot`` (None for Kaminer)."""

    tau_cmd: np.ndarray
    s_dot: float
    xi_dot: np.ndarray | None = None


def _mv(A, x):
    """``A @ x`` over leading axes: A (..., 3, 3) or (3, 3), x (..., 3)."""
    return np.einsum("...ij,...j->...i", A, x)


@dataclass(frozen=True)
class PlantRows:
    """The plant parameters of ``k`` scenarios, each with a leading row axis.

    ``current`` (k, 2) [m/s] in NED; for the truth plant also its inertia ``M`` (k, 3, 3),
    ``Minv`` and damping ``D`` (k, 3, 3) (all None: the controller's nominal model). Beside
    the plant, the one per-scenario constant of the controller: ``k0`` (k,), the heading
    branch fixed at ``t = 0`` (:func:`pfctl.guidance.heading_branch`; None: not started,
    the wrapped heading error of :func:`pfctl.guidance.path_errors`).
    """

    current: np.ndarray
    M: np.ndarray | None = None
    Minv: np.ndarray | None = None
    D: np.ndarray | None = None
    k0: np.ndarray | None = None

    @property
    def heading_branch(self) -> np.ndarray:
        """``k0`` of every row (k,) (zeros when not set)."""
        return np.zeros(self.n) if self.k0 is None else self.k0

    @classmethod
    def of(cls, truths: list[TruthPlant | None], currents) -> PlantRows:
        """Rows from one truth plant (or None) and one current per scenario."""
        cur = np.asarray(currents, float).reshape(len(truths), 2)
        if truths[0] is None:
            return cls(cur)
        return cls(cur, M=np.stack([p.M for p in truths]),
                   Minv=np.stack([p.Minv for p in truths]),
                   D=np.stack([p.D for p in truths]))

    @property
    def n(self) -> int:
        return self.current.shape[0]

    def take(self, rows) -> PlantRows:
        """The rows ``rows`` (an index array; repeats allowed)."""
        k0 = None if self.k0 is None else self.k0[rows]
        if self.M is None:
            return PlantRows(self.current[rows], k0=k0)
        return PlantRows(self.current[rows], self.M[rows], self.Minv[rows], self.D[rows],
                         k0=k0)


@dataclass(frozen=True)
class ClosedLoop:
    """Stateless description of the loop; time and state travel beside it."""

    controller: Controller
    path: Path
    vessel: Vessel
    """The controller's model; also the plant when ``truth`` is None."""
    truth: TruthPlant | None
    allocator: Allocator | None
    """None: ``tau_cmd`` clipped to ``tau_max`` per DOF (or applied as is if not ``limit``)."""
    limit: bool = True
    current: np.ndarray = field(default_factory=lambda: np.zeros(2))
    time_constant: np.ndarray | None = None
    """Shaft-speed time constants of the thrusters [s]; None: instantaneous thrust."""
    baseline: BaselineController | None = None
    """The ILOS + PID baseline (``simulation.controller: ilos_pid``); None: the Kaminer
    ``controller``. Its states ``xi`` follow the thrust states: ``X[ix_xi]``."""
    current_law: current_mod.CurrentLaw | None = None
    """The current-compensating law (``simulation.law: feedforward_current``); its
    observer states ``[q_hat, V_hat]`` follow the baseline's: ``X[ix_obs]``."""
    current_turn: float = 0.0
    """Turn rate of the current's direction [rad/s]; nonzero: the state ``X[ix_turn]``."""
    rows: PlantRows = field(init=False, repr=False, compare=False)
    """The plant of each row: one row from ``truth`` and ``current`` (so that
    ``dataclasses.replace`` of either takes effect), or those of :meth:`for_rows`."""

    def __post_init__(self):
        object.__setattr__(self, "rows", PlantRows.of([self.truth], [self.current]))

    # ---- construction --------------------------------------------------------------
    def for_rows(self, truths: list[TruthPlant | None], currents) -> ClosedLoop:
        """This loop for ``k`` scenarios that differ only in their plant: one truth plant
        (all None or none None) and one current (2,) [m/s] each."""
        if any(t is None for t in truths) != all(t is None for t in truths):
            raise ValueError("all rows need a truth plant or none")
        return self._with_rows(PlantRows.of(list(truths), currents))

    def take(self, rows) -> ClosedLoop:
        """The loop of the scenarios ``rows`` (index array into :attr:`rows`)."""
        return self._with_rows(self.rows.take(rows))

    def started(self, X0) -> ClosedLoop:
        """This loop with the heading branch ``k0`` of each row fixed by its initial state
        ``X0`` (n_states,) or (k, n_states) (docs/theory.md sec. 3.5): ``psi_f(0)`` is in
        ``[-pi, pi)`` and ``psi_f`` is continuous afterwards. Idempotent."""
        X0 = np.atleast_2d(np.asarray(X0, float))
        k0 = heading_branch(X0[:, 2], X0[:, IX_S], self.path)
        if len(k0) == 1 and self.rows.n > 1:
            k0 = np.repeat(k0, self.rows.n)
        return self._with_rows(dataclasses.replace(self.rows, k0=k0))

    def _with_rows(self, rows: PlantRows) -> ClosedLoop:
        new = copy.copy(self)
        object.__setattr__(new, "rows", rows)
        return new

    # ---- layout --------------------------------------------------------------------
    @property
    def n_thrust_states(self) -> int:
        return len(self.time_constant) if self.has_thrust_states else 0

    @property
    def ix_xi(self) -> slice:
        """Slice of the baseline controller's states in ``X`` (empty for Kaminer)."""
        i = IX_F + self.n_thrust_states
        return slice(i, i + (self.baseline.n_states if self.baseline is not None else 0))

    @property
    def ix_obs(self) -> slice:
        """Slice of the current law's observer states ``[q_hat_x, q_hat_y, V_hat_x,
        V_hat_y]`` and its bias observer's ``[nu_hat (3), b_hat (3)]`` (empty without the
        current law; :data:`pfctl.current.STATE_NAMES`)."""
        i = self.ix_xi.stop
        return slice(i, i + (10 if self.current_law is not None else 0))

    @property
    def ix_turn(self) -> slice:
        """Slice of the turning current's direction ``theta_c`` (empty if constant)."""
        i = self.ix_obs.stop
        return slice(i, i + (1 if self.current_turn != 0 else 0))

    @property
    def n_states(self) -> int:
        return self.ix_turn.stop

    @property
    def ix_xc(self) -> list[int]:
        """Indices in ``X`` of the controller's own states, ``xc``: the target's arc
        length ``s`` first, then the controller's internal states (the baseline's ``xi``,
        the observer's ``q_hat, V_hat``: :data:`pfctl.current.STATE_NAMES`).
        ``sim.h5``'s ``/sim/xc`` and the exported controller's ``xc`` use this order, with
        the heading branch ``k0`` (a constant of the run, :meth:`started`; not integrated)
        inserted after ``s``."""
        return [IX_S, *range(self.ix_xi.start, self.ix_xi.stop),
                *range(self.ix_obs.start, self.ix_obs.stop)]

    @property
    def has_thrust_states(self) -> bool:
        return self.time_constant is not None and bool(np.any(self.time_constant > 0))

    def initial_state(self, eta0, nu0) -> np.ndarray:
        """Initial state(s) with the target at the path point closest to the vessel:
        ``eta0, nu0`` (3,) or (k, 3) -> (n_states,) or (k, n_states). The heading
        ``X[2]`` is ``psi0`` as given and integrated without wrapping; the run's heading
        branch ``k0`` is fixed from this state by :meth:`started`."""
        eta0, nu0 = np.asarray(eta0, float), np.asarray(nu0, float)
        X = np.zeros(eta0.shape[:-1] + (self.n_states,))
        X[..., IX_ETA] = eta0
        X[..., IX_NU] = nu0
        X[..., IX_S] = self.path.closest(eta0[..., :2])
        if self.current_law is not None:  # q_hat = q, V_hat = 0, nu_hat = nu, b_hat = 0
            X[..., self.ix_obs.start:self.ix_obs.start + 2] = eta0[..., :2]
            X[..., self.ix_obs.start + 4:self.ix_obs.start + 7] = nu0
        if self.current_turn != 0:
            cur = self.rows.current
            X[..., self.ix_turn.start] = np.arctan2(cur[:, 1], cur[:, 0])
        return X

    # ---- stages ----------------------------------------------------------------------
    def current_of(self, X):
        """``(V_c, V_c_dot)`` (k, 2) each [m/s, m/s^2] at states ``X`` (k, n_states)."""
        cur = np.broadcast_to(self.rows.current, (X.shape[0], 2))
        if self.current_turn == 0:
            return cur, np.zeros_like(cur)
        sp, th = np.hypot(cur[:, 0], cur[:, 1]), X[:, self.ix_turn.start]
        cur = np.stack([sp * np.cos(th), sp * np.sin(th)], -1)
        return cur, self.current_turn * np.stack([-cur[:, 1], cur[:, 0]], -1)

    def kinematics(self, eta, nu, cur=None):
        """``eta_dot = R(psi) nu + V_c`` (k, 3) [m/s, m/s, rad/s]; ``cur`` (k, 2) the
        current (default the rows' constant one)."""
        cur = self.rows.current if cur is None else cur
        c, sn = np.cos(eta[:, 2]), np.sin(eta[:, 2])
        return np.stack([c * nu[:, 0] - sn * nu[:, 1] + cur[:, 0],
                         sn * nu[:, 0] + c * nu[:, 1] + cur[:, 1], nu[:, 2]], axis=-1)

    def allocate(self, tau_cmd):
        """Thrusts (k, n_thr) for ``tau_cmd`` (k, 3): the allocator's pseudo-inverse for
        every row, its exact box-constrained solution only for rows out of limits."""
        return self.allocator.allocate_many(tau_cmd)

    def actuate(self, tau_cmd, X):
        """``(f_cmd, f, tau)``: thrusts asked (None without a thruster table), thrusts
        acting (``K |n| n`` of the shaft-speed states when the thrusters have time
        constants) and the generalized force they deliver (k, 3) [N, N, N m]."""
        nthr = self.n_thrust_states
        f_cmd = self.allocate(tau_cmd) if self.allocator is not None else None
        f = self.vessel.thrusters.thrust(X[:, IX_F:IX_F + nthr]) if nthr else f_cmd
        if self.allocator is not None:
            tau = f @ self.allocator.thrusters.T.T
        elif self.limit:
            tau = np.clip(tau_cmd, -self.vessel.tau_max, self.vessel.tau_max)
        else:
            tau = tau_cmd
        return f_cmd, f, tau

    def plant(self, nu, tau):
        """``nu_dot`` (k, 3): ``M^-1 (tau - D(u) nu)`` for the nominal model,
        ``M_t^-1 (tau - C(nu) nu - D_t nu)`` for the truth plant."""
        pr = self.rows
        if pr.M is None:
            ves = self.vessel
            return _mv(ves.Minv, tau - _mv(ves.D(nu[:, 0]), nu))
        return _mv(pr.Minv, tau - coriolis(pr.M, nu) - _mv(pr.D, nu))

    def s_rate(self, s, s_dot):
        """The target's speed, stopped at the ends of an open path [m/s]."""
        if self.path.closed:
            return s_dot
        L = self.path.length
        return np.where(((s >= L) & (s_dot > 0)) | ((s <= 0) & (s_dot < 0)), 0.0, s_dot)

    # ---- the right-hand side ---------------------------------------------------------
    def evaluate(self, t, X=None) -> dict:
        """Every signal of the loop at states ``X`` (n_states,) or (k, n_states);
        ``evaluate(t, X)`` or ``evaluate(X)`` (the loop is autonomous).

        Keys: those of :meth:`pfctl.control.Controller.command` (or of the baseline's
        ``command``) and ``tau, f_cmd, f, nu_dot, eta_dot, s_dot_applied``; with a leading
        axis of length k, or none for one state.
        """
        if X is None:
            X = t
        X = np.asarray(X, float)
        if X.ndim == 1:
            return {k: (v[0] if isinstance(v, np.ndarray) and v.ndim else v)
                    for k, v in self.evaluate(X[None]).items()}
        eta, nu, s = X[:, 0:3], X[:, 3:6], X[:, IX_S]
        cur, cur_dot = self.current_of(X)
        eta_dot = self.kinematics(eta, nu, cur)
        k0 = self.rows.k0  # None before started(): the wrapped heading error
        if self.baseline is None and self.current_law is not None:
            from . import current as current_mod

            ob = X[:, self.ix_obs]
            sig = current_mod.command(self.controller, self.current_law, eta, nu, s,
                                      ob[:, :2], ob[:, 2:4], self.path, grad=False, k0=k0,
                                      nu_hat=ob[:, 4:7], b_hat=ob[:, 7:10])
        elif self.baseline is None:
            sig = self.controller.command(eta, nu, s, self.path, k0)
        else:
            sig = self.baseline.command(eta, nu, s, X[:, self.ix_xi], self.path,
                                        eta_dot[:, :2])
            if k0 is not None:  # recorded only: the same continuous lift
                sig["psi_f"] = path_errors(eta, s, self.path, k0)[2]
        f_cmd, f, tau = self.actuate(sig["tau_cmd"], X)
        nu_dot = self.plant(nu, tau)
        sd = self.s_rate(s, sig["s_dot"])
        sig.update(tau=tau, f_cmd=f_cmd, f=f, nu_dot=nu_dot, eta_dot=eta_dot,
                   s_dot_applied=sd, current=cur, current_dot=cur_dot)
        return sig

    def rhs(self, t, X=None):
        """``dX/dt`` at ``X`` (n_states,) or (k, n_states); ``rhs(t, X)`` (the
        integrators' signature) or ``rhs(X)``. The loop is autonomous: ``t`` is unused."""
        if X is None:
            X = t
        X = np.asarray(X, float)
        if X.ndim == 1:
            return self._rhs_rows(X[None])[0]
        return self._rhs_rows(X)

    def _rhs_rows(self, X):
        sig = self.evaluate(X)
        dX = np.empty_like(X)
        dX[:, 0:3] = sig["eta_dot"]
        dX[:, 3:6] = sig["nu_dot"]
        dX[:, IX_S] = sig["s_dot_applied"]
        n = self.n_thrust_states
        if n:
            tc = np.maximum(self.time_constant, 1e-9)
            n_cmd = self.vessel.thrusters.shaft_speed(sig["f_cmd"])  # |n_cmd| <= n_max
            dX[:, IX_F:IX_F + n] = (n_cmd - X[:, IX_F:IX_F + n]) / tc
        if self.baseline is not None:
            dX[:, self.ix_xi] = sig["xi_dot"]
        elif self.current_law is not None:
            dX[:, self.ix_obs] = sig["state_dot"][:, 1:]
        if self.current_turn != 0:
            dX[:, self.ix_turn] = self.current_turn
        return dX

    # ---- held command (sampled controller) --------------------------------------------
    def sample(self, X, sig: dict | None = None) -> Held:
        """The command a sampled controller computes at a sample instant from ``X``
        (n_states,): the continuous law's ``tau_cmd`` and the rates of its own states
        (target speed ``s_dot``, the baseline's ``xi_dot``), which it then holds.
        ``sig``: :meth:`evaluate` of ``X`` when the caller has it."""
        sig = self.evaluate(np.asarray(X, float)) if sig is None else sig
        xi = sig.get("xi_dot") if self.baseline is not None else None
        return Held(np.asarray(sig["tau_cmd"], float), float(sig["s_dot"]),
                    None if xi is None else np.asarray(xi, float))

    def held_rhs(self, tau_cmd, s_dot: float, xi_dot=None):
        """``rhs(t, X)`` (one state) of the loop with the command held: ``tau_cmd`` (3,)
        [N, N, N m] (allocated here, once), the target speed ``s_dot`` [m/s] and the
        baseline's ``xi_dot`` (its states' held rates). Plant, kinematics, current and
        thruster lags as in :meth:`rhs`; only the controller is frozen (zero-order
        hold). Used between the samples of a sampled run (:mod:`pfctl.simulate`)."""
        tau_cmd = np.asarray(tau_cmd, float)[None]
        X0 = np.zeros((1, self.n_states))
        f_cmd, _, tau0 = self.actuate(tau_cmd, X0)
        nthr = self.n_thrust_states
        tc = np.maximum(self.time_constant, 1e-9) if nthr else None
        T_thr = self.allocator.thrusters.T if self.allocator is not None else None
        n_cmd = self.vessel.thrusters.shaft_speed(f_cmd) if nthr else None
        sd = np.array([float(s_dot)])
        ix_xi = self.ix_xi

        if self.current_law is not None:
            raise ValueError("a held command for the current law is not modelled (its "
                             "observer's discrete propagation); use feedforward or paper")
        turn = self.ix_turn if self.current_turn != 0 else None

        def rhs(t, X):
            Xr = np.asarray(X, float)[None]
            dX = np.empty_like(Xr)
            nu = Xr[:, 3:6]
            dX[:, 0:3] = self.kinematics(Xr[:, 0:3], nu, self.current_of(Xr)[0])
            if turn is not None:
                dX[:, turn] = self.current_turn
            if nthr:  # shaft speeds n follow the held n_cmd; thrust K |n| n
                n = Xr[:, IX_F:IX_F + nthr]
                dX[:, IX_F:IX_F + nthr] = (n_cmd - n) / tc
                tau = self.vessel.thrusters.thrust(n) @ T_thr.T
            else:
                tau = tau0
            dX[:, 3:6] = self.plant(nu, tau)
            dX[:, IX_S] = self.s_rate(Xr[:, IX_S], sd)
            if xi_dot is not None:
                dX[:, ix_xi] = xi_dot
            return dX[0]

        return rhs

    def evaluate_held(self, X, tau_cmd, s_dot, xi_dot=None) -> dict:
        """:meth:`evaluate` at states ``X`` (k, n_states) with the command held: rows of
        ``tau_cmd`` (k, 3), ``s_dot`` (k,) (and ``xi_dot`` (k, n_xi)) replace the law's, so
        ``tau``, ``nu_dot``, ``s_dot_applied`` (and :meth:`V1_and_rate`) are those of the
        sampled loop; the law's own signals (errors, ``phi``, ``z``) are of ``X``."""
        X = np.asarray(X, float)
        eta, nu, s = X[:, 0:3], X[:, 3:6], X[:, IX_S]
        sig = self.evaluate(X)
        sig["tau_cmd"] = np.asarray(tau_cmd, float)
        sig["s_dot"] = np.asarray(s_dot, float)
        if xi_dot is not None:
            sig["xi_dot"] = np.asarray(xi_dot, float)
        f_cmd, f, tau = self.actuate(sig["tau_cmd"], X)
        sig.update(tau=tau, f_cmd=f_cmd, f=f, nu_dot=self.plant(nu, tau),
                   eta_dot=self.kinematics(eta, nu, self.current_of(X)[0]),
                   s_dot_applied=self.s_rate(s, sig["s_dot"]))
        return sig

    def error_rates(self, sig):
        """True ``(s1_dot, y1_dot, psi_f_dot)`` from ``eta_dot`` and the target's motion
        (signals of :meth:`evaluate` on k states)."""
        psi_c, kappa, s_dot = sig["psi_c"], sig["kappa"], sig["s_dot_applied"]
        c, sn = np.cos(psi_c), np.sin(psi_c)
        vx, vy = sig["eta_dot"][..., 0], sig["eta_dot"][..., 1]
        s1, y1 = sig["s1"], sig["y1"]
        return (-s_dot * (1 - kappa * y1) + c * vx + sn * vy,
                -kappa * s_dot * s1 - sn * vx + c * vy,
                sig["eta_dot"][..., 2] - kappa * s_dot)

    def V1_and_rate(self, sig):
        """``(V1, V1dot)`` along the actual motion; NaN for the baseline, which has no
        Lyapunov function."""
        if self.baseline is not None:
            nan = np.full(np.shape(sig["y1"]), np.nan)
            return nan, nan.copy()
        ctrl = self.controller
        if self.current_law is not None:
            from . import current as current_mod

            law = self.current_law
            return (current_mod.V1(ctrl, law, sig),
                    current_mod.V1_along(ctrl, law, sig, self.error_rates(sig),
                                         sig["nu_dot"], sig["s_dot_applied"]))
        V1 = ctrl.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"])
        return V1, ctrl.V1_rate(sig, self.error_rates(sig), sig["nu_dot"],
                                sig["s_dot_applied"])

    def current_signals(self, sig, X, V1, V1dot) -> dict:
        """The current law's recorded signals at states ``X`` (k, n_states): ``q_hat``,
        ``Vc_hat`` (the observer), ``Vc_used`` (the saturated estimate the law uses),
        ``Vc`` (the true current), ``V_T = V1 + beta W_o + beta_b W_b`` [m^2] and its exact
        rate ``V_T_dot`` [m^2/s] (docs/theory.md secs. 9.5, 9.11; ``W_b`` with the nominal
        model's bias ``f = 0``)."""
        from . import current as current_mod

        law = self.current_law
        ob = X[:, self.ix_obs]
        rate = sig["state_dot"][:, 1:]
        W, Wd = current_mod.observer_energy(law.observer, X[:, :2], ob[:, :2],
                                            sig["current"], ob[:, 2:4], sig["eta_dot"][:, :2],
                                            rate[:, :2], sig["current_dot"], rate[:, 2:4])
        if law.bias is not None and law.beta_b > 0:
            bo = law.bias
            e, g = bo.error(X[:, 3:6], ob[:, 4:7], ob[:, 7:10])
            Wb, Wbd = bo.energy(e, g, sig["nu_dot"] - rate[:, 4:7], -rate[:, 7:10])
            W, Wd = W + law.beta_b / law.beta * Wb, Wd + law.beta_b / law.beta * Wbd
        return dict(q_hat=ob[:, :2], Vc_hat=ob[:, 2:4], Vc_used=sig["Vu"], Vc=sig["current"],
                    V_T=V1 + law.beta * W, V_T_dot=V1dot + law.beta * Wd)

    # ---- events --------------------------------------------------------------------
    def events(self, X, max_cross_track: float, max_speed: float) -> np.ndarray:
        """Terminal-event values (k, n_events) in the order of
        :data:`pfctl.trajectory.EVENT_NAMES`; an event fires where its column crosses
        zero downwards: ``|y1|`` and ``|nu|`` (yaw rate times the vessel length) limits,
        a non-finite state and, on an open path, its end."""
        _, y1, *_ = path_errors(X[:, :3], X[:, IX_S], self.path)
        cols = [max_cross_track - np.abs(y1),
                max_speed - np.max(np.abs(X[:, 3:6] * [1, 1, self.vessel.length]), axis=-1),
                np.where(np.all(np.isfinite(X), axis=-1), 1.0, -1.0)]
        if not self.path.closed:
            cols.append(self.path.length - X[:, IX_S] - 1e-6)
        return np.stack(cols, axis=-1)


