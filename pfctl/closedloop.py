"""The closed loop of plant, actuators and controller: state layout and ``rhs(t, X)`` only.

State ``X = [x, y, psi, u, v, r, s, f_1 .. f_n]``: ``eta`` in NED [m, m, rad], ``nu``
relative to the water [m/s, m/s, rad/s], the target's arc length ``s`` [m], and the
thrusts [N] when the thrusters have time constants. The errors ``s1, y1, psi_f`` are
computed from ``eta`` and the path point at ``s``, never integrated.

Kinematics ``eta_dot = R(psi) nu + V_c`` (constant current ``V_c`` in NED); plant either the
controller's model ``M nu' + D(u) nu = tau`` or the truth model of
:class:`pfctl.vessel.TruthPlant`. No integration here (see :mod:`pfctl.simulate`).

``rhs`` here is the reference. The single-run integrator uses its scalar copy in
:mod:`pfctl.kernel`; a change to the loop, the laws (:mod:`pfctl.control`,
:mod:`pfctl.guidance`), the paths, the plant or the allocation needs the same change
there, and ``tests/test_kernel.py`` fails until both agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .allocation import Allocator
from .baseline import BaselineController
from .control import Controller
from .paths import Path
from .vessel import TruthPlant, Vessel

IX_ETA = slice(0, 3)
IX_NU = slice(3, 6)
IX_S = 6
IX_F = 7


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
    """Thruster time constants [s]; None: instantaneous thrust."""
    baseline: BaselineController | None = None
    """The ILOS + PID baseline (``simulation.controller: ilos_pid``); None: the Kaminer
    ``controller``. Its states ``xi`` follow the thrust states: ``X[ix_xi]``."""

    @property
    def n_thrust_states(self) -> int:
        return len(self.time_constant) if self.has_thrust_states else 0

    @property
    def ix_xi(self) -> slice:
        """Slice of the baseline controller's states in ``X`` (empty for Kaminer)."""
        i = IX_F + self.n_thrust_states
        return slice(i, i + (self.baseline.n_states if self.baseline is not None else 0))

    @property
    def n_states(self) -> int:
        if self.baseline is not None:
            return self.ix_xi.stop
        return IX_F + (len(self.time_constant) if self.has_thrust_states else 0)

    @property
    def has_thrust_states(self) -> bool:
        return self.time_constant is not None and bool(np.any(self.time_constant > 0))

    def initial_state(self, eta0, nu0) -> np.ndarray:
        """Initial state with the target at the path point closest to the vessel."""
        X = np.zeros(self.n_states)
        X[IX_ETA] = eta0
        X[IX_NU] = nu0
        X[IX_S] = self.path.closest(np.asarray(eta0[:2], float))
        return X

    # ---- pieces ------------------------------------------------------------------
    def thrust_command(self, tau_cmd):
        """Thrusts asked of the thrusters (or None without a thruster table)."""
        if self.allocator is None:
            return None
        return self.allocator.allocate(tau_cmd)

    def applied(self, tau_cmd, f):
        """Generalized force the actuators deliver."""
        if self.allocator is not None:
            return self.allocator.thrusters.T @ f
        if self.limit:
            return np.clip(tau_cmd, -self.vessel.tau_max, self.vessel.tau_max)
        return tau_cmd

    def nu_dot(self, nu, tau):
        if self.truth is None:
            return self.vessel.Minv @ (tau - self.vessel.D(nu[0]) @ nu)
        tr = self.truth
        return tr.Minv @ (tau - tr.coriolis(nu) - tr.D @ nu)

    def s_rate(self, s, s_dot):
        """The target stops at the ends of an open path."""
        if not self.path.closed and ((s >= self.path.length and s_dot > 0)
                                     or (s <= 0 and s_dot < 0)):
            return 0.0
        return s_dot

    # ---- the right-hand side -----------------------------------------------------
    def evaluate(self, t, X) -> dict:
        """Every signal of the loop at one state (used by ``rhs`` and for recording)."""
        if self.baseline is not None:
            return self._evaluate_baseline(t, X)
        eta, nu, s = X[IX_ETA], X[IX_NU], X[IX_S]
        sig = self.controller.command(eta, nu, s, self.path)
        tau_cmd = sig["tau_cmd"]
        f_cmd = self.thrust_command(tau_cmd)
        f = X[IX_F:] if self.has_thrust_states else f_cmd
        tau = self.applied(tau_cmd, f)
        nu_dot = self.nu_dot(nu, tau)
        c, sn = np.cos(eta[2]), np.sin(eta[2])
        eta_dot = np.array([c * nu[0] - sn * nu[1] + self.current[0],
                            sn * nu[0] + c * nu[1] + self.current[1], nu[2]])
        s_dot = self.s_rate(s, sig["s_dot"])
        sig.update(tau=tau, f_cmd=f_cmd, f=f, nu_dot=nu_dot, eta_dot=eta_dot,
                   s_dot_applied=s_dot)
        return sig

    def _evaluate_baseline(self, t, X) -> dict:
        """``evaluate`` for the ILOS + PID baseline (same signal names)."""
        eta, nu, s = X[IX_ETA], X[IX_NU], X[IX_S]
        nthr = self.n_thrust_states
        c, sn = np.cos(eta[2]), np.sin(eta[2])
        eta_dot = np.array([c * nu[0] - sn * nu[1] + self.current[0],
                            sn * nu[0] + c * nu[1] + self.current[1], nu[2]])
        sig = self.baseline.command(eta, nu, s, X[self.ix_xi], self.path, eta_dot[:2])
        tau_cmd = sig["tau_cmd"]
        f_cmd = self.thrust_command(tau_cmd)
        f = X[IX_F:IX_F + nthr] if nthr else f_cmd
        tau = self.applied(tau_cmd, f)
        nu_dot = self.nu_dot(nu, tau)
        s_dot = self.s_rate(s, sig["s_dot"])
        sig.update(tau=tau, f_cmd=f_cmd, f=f, nu_dot=nu_dot, eta_dot=eta_dot,
                   s_dot_applied=s_dot)
        return sig

    def rhs(self, t, X):
        sig = self.evaluate(t, X)
        dX = np.empty_like(X)
        dX[IX_ETA] = sig["eta_dot"]
        dX[IX_NU] = sig["nu_dot"]
        dX[IX_S] = sig["s_dot_applied"]
        if self.baseline is not None:
            n = self.n_thrust_states
            if n:
                tc = np.maximum(self.time_constant, 1e-9)
                dX[IX_F:IX_F + n] = (sig["f_cmd"] - X[IX_F:IX_F + n]) / tc
            dX[self.ix_xi] = sig["xi_dot"]
            return dX
        if self.has_thrust_states:
            tc = np.maximum(self.time_constant, 1e-9)
            dX[IX_F:] = (sig["f_cmd"] - X[IX_F:]) / tc
        return dX

    def error_rates(self, sig):
        """True ``(s1_dot, y1_dot, psi_f_dot)`` from ``eta_dot`` and the target's motion."""
        psi_c, kappa = sig["psi_c"], sig["kappa"]
        s_dot = sig["s_dot_applied"]
        c, sn = np.cos(psi_c), np.sin(psi_c)
        vx, vy = sig["eta_dot"][0], sig["eta_dot"][1]
        s1, y1 = sig["s1"], sig["y1"]
        return (-s_dot * (1 - kappa * y1) + c * vx + sn * vy,
                -kappa * s_dot * s1 - sn * vx + c * vy,
                sig["eta_dot"][2] - kappa * s_dot)

    def V1_and_rate(self, sig):
        """``(V1, V1dot)``; NaN for the baseline, which has no Lyapunov function."""
        if self.baseline is not None:
            return float("nan"), float("nan")
        ctrl = self.controller
        V1 = ctrl.V1(sig["s1"], sig["y1"], sig["psi_f"], sig["z"])
        return V1, ctrl.V1_rate(sig, self.error_rates(sig), sig["nu_dot"],
                                sig["s_dot_applied"])
