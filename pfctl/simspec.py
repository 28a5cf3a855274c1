"""The ``simulation`` section of the spec: initial state, plant (current, truth-model
errors), the ILOS + PID baseline's gains, the integrator and the sampled-data controller
(typed, strict, frozen; re-exported by :mod:`pfctl.spec`). No I/O."""

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .ranges import ATOL_MIN, CUSTOM_SPEED_LIMIT, DOMAIN, RTOL_MIN
from .spectypes import Angle, Coord, Scale, Speed, _Frozen, defaults


class InitialState(_Frozen):
    x: Coord = 0.0
    """North [m]."""
    y: Coord = 0.0
    """East [m]."""
    psi: Angle = 0.0
    """Heading [rad] (``psi_deg``)."""
    u: Speed = 0.0
    """Surge speed [m/s] (supply vessel: |u| <= 3 m/s)."""
    v: Speed = 0.0
    """Sway speed [m/s] (supply vessel: |v| <= 3 m/s)."""
    r: Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)] = 0.0
    """Yaw rate [rad/s]."""


class Current(_Frozen):
    speed: Annotated[float, Field(ge=0, le=CUSTOM_SPEED_LIMIT, allow_inf_nan=False)] = 0.0
    """[m/s] (supply vessel: at most 3 m/s)."""
    direction: Angle = 0.0
    """Direction the current flows towards [rad] (``direction_deg``), NED."""
    turn_rate: Annotated[float, Field(ge=-0.1, le=0.1, allow_inf_nan=False)] = 0.0
    """Rate at which the current's direction turns [rad/s]: a slowly
    varying current ``V_c(t) = speed (cos, sin)(direction + turn_rate t)`` with
    ``|V_c'| = speed |turn_rate|`` [m/s^2]; 0: constant."""


class PlantSpec(_Frozen):
    model: Literal["nominal", "truth"] = "nominal"
    """``nominal``: the controller's model ``M nu' + D(u) nu = tau``; ``truth``: 3-DOF with
    rigid-body and added-mass Coriolis and the scale errors below."""
    M_scale: tuple[Scale, Scale, Scale] = (1.0, 1.0, 1.0)
    """Factors on the diagonal of M (surge, sway, yaw) the controller does not know."""
    D_scale: tuple[Scale, Scale, Scale] = (1.0, 1.0, 1.0)
    """Factors on the rows of D0 (surge, sway, yaw) the controller does not know."""
    q: tuple[Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)], ...] | None = None
    """Values of the ``vessel.uncertainty`` scalars in the truth plant, one per scalar in
    order (``M(q)``, ``D0(q)``, before the scale factors); default: their nominal values,
    which the controller assumes. Truth model only."""
    current: Current = Field(default_factory=defaults(Current))

    @model_validator(mode="after")
    def _pos(self):
        if min(self.M_scale) <= 0 or min(self.D_scale) <= 0:
            raise ValueError("scale factors must be > 0")
        if self.q is not None and self.model != "truth":
            raise ValueError("q applies to the truth plant; set model: truth (the nominal "
                             "plant is the controller's model at the nominal q)")
        return self


Bandwidth = Annotated[float, Field(ge=1e-4, le=10, allow_inf_nan=False)]


class BaselineSpec(_Frozen):
    """Industry baseline: integral line-of-sight guidance (Fossen 2011, sec. 10.3.3; MSS
    ``ILOSpsi``; Borhaug, Pavlov and Pettersen 2008) with PID velocity/heading control, using
    the same thrust allocation. Tuned by the published rules from the vessel's model
    (:mod:`pfctl.baseline`, docs/theory.md sec. 7): leave ``lookahead`` and ``kappa`` unset
    to have them follow the vessel length and ``guidance.u_d``."""

    lookahead: Annotated[float, Field(ge=1, le=DOMAIN, allow_inf_nan=False)] | None = None
    """Look-ahead distance Delta [m]; none: ``lookahead_lengths`` ship lengths
    (``vessel.length``)."""
    lookahead_lengths: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0
    """Delta in ship lengths when ``lookahead`` is unset [-] (rule: 1 to 2)."""
    kappa: Annotated[float, Field(gt=0, le=CUSTOM_SPEED_LIMIT, allow_inf_nan=False)] | None = None
    """ILOS integral gain sigma, a speed [m/s] (the integral state is a time, ``y_int' =
    Delta y1 / (Delta^2 + (y1 + sigma y_int)^2)``); none: ``u_d / (4 los_damping^2)``, the
    linearized cross-track loop's damping. Stability needs ``0 < sigma < u_d - V_max``
    (``V_max``: the largest current)."""
    los_damping: Annotated[float, Field(ge=0.01, le=100, allow_inf_nan=False)] = 0.7071067811865476
    """Relative damping of the linearized ILOS cross-track loop, ``zeta = sqrt(u_d /
    sigma) / 2``, used when ``kappa`` is unset [-]."""
    surge_bandwidth: Bandwidth = 0.1
    """Closed-loop bandwidth of the surge-speed PI loop (double pole) [rad/s]."""
    heading_bandwidth: Bandwidth = 0.064
    """Bandwidth w_b of the heading PID loop [rad/s]; its natural frequency is ``w_n = w_b /
    sqrt(1 - 2 zeta^2 + sqrt(4 zeta^4 - 4 zeta^2 + 2))`` (Fossen 2011, ch. 12; 2021 ed.,
    sec. 15.3); 0.064: w_n = 0.099 at zeta = 1."""
    sway_bandwidth: Bandwidth = 0.1
    """Bandwidth of the sway-velocity (v -> v_d = 0) P loop [rad/s]."""
    zeta: Annotated[float, Field(ge=0.01, le=100, allow_inf_nan=False)] = 1.0
    """Relative damping of the heading loop [-]."""


MAX_SAMPLE_TIME = 100.0
"""Largest ``simulation.sample_time`` [s] a spec may ask for."""
MAX_DELAY_SAMPLES = 10
"""Largest ``simulation.delay`` in sample times."""


class SimulationSpec(_Frozen):
    controller: Literal["kaminer", "ilos_pid"] = "kaminer"
    """``kaminer``: the paper's path-following controller (law below); ``ilos_pid``: the
    baseline of :class:`BaselineSpec`."""
    baseline: BaselineSpec = Field(default_factory=defaults(BaselineSpec))
    law: Literal["feedforward", "paper", "feedforward_current"] = "feedforward"
    """``feedforward``: the corrected law (docs/theory.md sec. 4); ``paper``: as printed;
    ``feedforward_current``: the current-compensating law with a current observer
    (sec. 9), gains ``design.current_max`` and ``design.observer``."""
    t_final: Annotated[float, Field(gt=0, le=1e10, allow_inf_nan=False)] = 400.0
    """[s]; with ``output_rate`` at most 200001 samples (``t_final * output_rate + 1``)."""
    output_rate: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    """Samples per second in sim.h5 [Hz]."""
    initial: InitialState = Field(default_factory=defaults(InitialState))
    plant: PlantSpec = Field(default_factory=defaults(PlantSpec))
    allocation: bool = True
    """Allocate tau to the thrusters within their limits (else apply tau_cmd)."""
    method: Literal["auto", "DOPRI5", "RK45", "DOP853", "LSODA", "Radau", "BDF"] = "auto"
    """``auto``: DOPRI5 (pfctl.ode) for the feedforward law, LSODA for the stiff paper law;
    the others are scipy's solve_ivp methods."""
    rtol: Annotated[float, Field(ge=RTOL_MIN, le=0.1, allow_inf_nan=False)] = 1e-6
    """Relative tolerance of the integrator [-] (not below 1e-12: float64 holds 16 digits)."""
    atol: Annotated[float, Field(ge=ATOL_MIN, le=1, allow_inf_nan=False)] = 1e-8
    """Absolute tolerance of the integrator [state units]."""
    max_cross_track: Annotated[float, Field(gt=0, le=4 * DOMAIN, allow_inf_nan=False)] = 1e4
    """|y1| beyond this ends the run as divergent [m] (also at t = 0)."""
    max_speed: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = 100.0
    """|nu| beyond this (m/s) ends the run as divergent."""
    sample_time: Annotated[float, Field(ge=0, le=MAX_SAMPLE_TIME, allow_inf_nan=False)] = 0.0
    """Period ``T`` of the sampled controller [s]; 0 (default): the continuous law. With
    ``T > 0`` the controller samples ``eta, nu`` and its states at ``t_k = k T``, computes
    ``tau`` and holds it (zero-order hold) from ``t_k + delay`` until the next update
    arrives; its states propagate as ``s_{k+1} = s_k + T s_dot_k`` (docs/theory.md
    sec. 10). The plant is integrated exactly between samples (DOPRI5, method ``auto`` or
    ``DOPRI5`` only); verify certifies the loop only for ``T <= T_max``."""
    delay: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    """Computation/transport delay ``d`` [s] between the sample and the application of its
    ``tau``: ``0 <= delay <= 10 sample_time`` (at most ten updates in flight); needs
    ``sample_time > 0``. Fixed in seconds: a fractional part holds the previous force for
    the first ``delay mod T`` of each period."""

    @model_validator(mode="after")
    def _sampled(self):
        T, d = self.sample_time, self.delay
        if d > 0 and T == 0:
            raise ValueError("simulation.delay needs simulation.sample_time > 0 (the "
                             "continuous law has no delay)")
        if T > 0 and d > MAX_DELAY_SAMPLES * T * (1 + 1e-12):
            raise ValueError(f"simulation.delay = {d:g} s: expected at most "
                             f"{MAX_DELAY_SAMPLES} sample times ({MAX_DELAY_SAMPLES * T:g} s)")
        if T > 0 and self.law == "feedforward_current":
            raise ValueError("simulation.sample_time > 0 with law feedforward_current: the "
                             "sampled run models the laws feedforward and paper (and the "
                             "ilos_pid baseline), not the current observer's discrete "
                             "propagation; expected sample_time: 0")
        if T > 0 and self.method not in ("auto", "DOPRI5"):
            raise ValueError(f"simulation.method = {self.method}: a sampled run "
                             "(sample_time > 0) is integrated by DOPRI5; expected auto or "
                             "DOPRI5")
        if T > self.t_final:
            raise ValueError(f"simulation.sample_time = {T:g} s: expected at most "
                             f"t_final = {self.t_final:g} s")
        return self
