"""The study spec: typed, strict, frozen (pydantic v2).

Every field has units in its description, a default where one makes sense, and bounds.
Unknown keys are errors (``extra="forbid"``); strings are never coerced to numbers.
Angles are radians here; the YAML edge (``pfctl.io.yamlspec``) converts ``*_deg`` keys.
This module does no I/O and imports no geometry: checks that need the built model (the
waypoint fillets, ``M(q)`` on the uncertainty box) are in :mod:`pfctl.build`.
"""

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, field_validator, model_validator

from .ranges import (  # noqa: F401 - the ranges are part of this module's interface
    ANGLE_LIMIT,
    ATOL_MIN,
    COMBINATIONS,
    COND_MAX,
    CUSTOM_SPEED_LIMIT,
    DOMAIN,
    GAIN_MAX,
    MATRIX_MAX,
    MAX_CORNERS,
    MAX_GRID,
    MAX_INERTIA_SCALARS,
    MAX_LMI_WORK,
    MAX_SAMPLES,
    MAX_TURN_RATE,
    MIN_RADIUS,
    RANGE_WHY,
    RTOL_MIN,
    SAMPLE_BYTES,
    SECONDS_PER_CORNER_SOLVE,
    SPEED_LIMIT,
    SUPPLY_HALF_LENGTH,
    _finite_matrix,
    _normalized,
    check_combinations,
    lmi_solves,
)
from .simspec import (  # noqa: F401 - the simulation section, re-exported
    MAX_DELAY_SAMPLES,
    MAX_SAMPLE_TIME,
    BaselineSpec,
    Current,
    InitialState,
    PlantSpec,
    SimulationSpec,
)
from .spectypes import (  # noqa: F401 - the types are part of this module's interface
    Angle,
    Arm,
    Coord,
    Entry,
    FiniteFloat,
    Force,
    Length,
    Matrix3,
    NonNegFloat,
    PosFloat,
    PosSpeed,
    Radius,
    Scale,
    Speed,
    TimeConstant,
    Vec2,
    Vec3,
    _Frozen,
    defaults,
)


# --------------------------------------------------------------------------- vessel
class ThrusterTable(_Frozen):
    """Thruster layout: ``tau = T f``, ``f_i = K_i |n_i| n_i`` [N], ``|n_i| <= n_max_i``."""

    T: tuple[tuple[Arm, ...], tuple[Arm, ...], tuple[Arm, ...]]
    """Configuration matrix, 3 x n: rows surge [-], sway [-], yaw arm [m]."""
    K: tuple[Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)], ...]
    """Thrust coefficients [N/rpm^2], one per thruster."""
    n_max_rpm: tuple[Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)], ...]
    """Shaft speed limits [rpm], one per thruster."""
    time_constant: tuple[TimeConstant, ...] | None = None
    """First-order thrust time constants [s]; none or 0 means instantaneous (at most 60 s:
    a slower thruster is not one the law can use)."""

    @model_validator(mode="after")
    def _shapes(self):
        n = len(self.T[0])
        if n > 64:
            raise ValueError(f"{n} thrusters; expected at most 64")
        if any(len(row) != n for row in self.T):
            raise ValueError("T rows must all have the same length")
        if len(self.K) != n or len(self.n_max_rpm) != n:
            raise ValueError(f"K and n_max_rpm must have one entry per thruster ({n})")
        if self.time_constant is not None and len(self.time_constant) != n:
            raise ValueError(f"time_constant must have one entry per thruster ({n})")
        if n == 0 or np.linalg.matrix_rank(_normalized(np.asarray(self.T, float))) < 3:
            raise ValueError("T must have rank 3 (the vessel must be fully actuated)")
        return self


class UncertainParameter(_Frozen):
    """An unmeasured scalar ``q`` entering the model affinely:
    ``M += q * M_coef`` and ``D += q * D_coef``.

    It is not measured: the controller uses ``nominal`` and the design covers
    ``[min, max]`` with gains that do not depend on ``q``. The model's ``M`` and ``D0``
    are the values at ``q = 0``. With an ``M_coef`` the closed loop ``M(q)^-1 (..)`` is not
    affine in ``q`` and the design uses the descriptor form of C.2 and C.3
    (docs/theory.md sec. 5.8).
    """

    name: str
    D_coef: Matrix3 | None = None
    """Damping coefficient matrix [SI damping units per unit of q]; default zero."""
    M_coef: Matrix3 | None = None
    """Inertia coefficient matrix, symmetric [kg, kg m, kg m^2 per unit of q]; default
    zero. ``M(q)`` must stay positive definite on ``[min, max]``."""
    min: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
    max: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
    nominal: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)] | None = None
    """Value the controller assumes; default: the midpoint."""

    @model_validator(mode="after")
    def _range(self):
        if not self.min < self.max:
            raise ValueError(f"min must be < max, got min={self.min}, max={self.max}")
        if self.nominal is not None and not self.min <= self.nominal <= self.max:
            raise ValueError("nominal must lie in [min, max]")
        if self.D_coef is None and self.M_coef is None:
            raise ValueError("give D_coef, M_coef or both (the matrices q multiplies)")
        if self.D_coef is not None:
            _finite_matrix(self.D_coef, "D_coef")
        if self.M_coef is not None:
            Mc = _normalized(_finite_matrix(self.M_coef, "M_coef"))
            if not np.allclose(Mc, Mc.T, rtol=1e-9, atol=1e-12):
                raise ValueError("M_coef must be symmetric (M(q) is an inertia matrix)")
        return self


class VesselSpec(_Frozen):
    """The vessel: the built-in supply vessel or user SI matrices."""

    model: Literal["supply", "custom"] = "supply"
    """``supply``: Fossen's MSS supply vessel (L = 76.2 m); ``custom``: give M, D0, D1."""
    x_g: FiniteFloat = 0.0
    """Longitudinal position of the centre of gravity [m]. Kept for old specs, and must be 0:
    the supply vessel's ``M`` (MSS) already holds its centre of gravity, and ``D1`` is
    derived from the total ``M`` (docs/theory.md sec. 2.1); for another CG give a custom
    vessel."""
    thruster_time_constant: TimeConstant | None = None
    """First-order thrust lag of the supply vessel's thrusters [s]; default 1 s (Fossen's
    shaft-speed time constant), 0 = ideal thrusters (supply vessel only; a custom table
    has ``thrusters.time_constant``)."""
    M: Matrix3 | None = None
    """Inertia matrix incl. added mass [kg, kg m, kg m^2] (custom)."""
    D0: Matrix3 | None = None
    """Damping at zero surge speed [SI] (custom)."""
    D1: Matrix3 | None = None
    """Damping change per unit surge speed, ``D(p) = D0 + p D1`` [SI per m/s] (custom)."""
    B_u: Matrix3 | None = None
    """Input matrix, ``tau = B_u u``; default identity (design at the level of tau)."""
    thrusters: ThrusterTable | None = None
    """Thruster table; default for ``supply``: its six thrusters."""
    tau_max: Vec3 | None = None
    """Generalized force capacity [N, N, N m]; default from the thrusters."""
    uncertainty: tuple[UncertainParameter, ...] = ()
    """Uncertain scalars: at most 6 (2^6 = 64 box corners, :data:`MAX_CORNERS`), at most 3
    of them in M."""

    @model_validator(mode="after")
    def _physical(self):
        if self.model == "custom":
            missing = [k for k in ("M", "D0", "D1") if getattr(self, k) is None]
            if missing:
                raise ValueError(f"custom vessel needs {', '.join(missing)}")
            if self.thrusters is None and self.tau_max is None:
                raise ValueError("custom vessel needs thrusters or tau_max")
            if self.thruster_time_constant is not None:
                raise ValueError("thruster_time_constant is for the built-in supply vessel; "
                                 "give thrusters.time_constant for a custom table")
        else:
            given = [k for k in ("M", "D0", "D1") if getattr(self, k) is not None]
            if given:
                raise ValueError(
                    f"{', '.join(given)} given for the built-in supply vessel; "
                    "set model: custom to use your own matrices")
        if self.x_g != 0.0:
            raise ValueError(
                f"x_g = {self.x_g:g} m has no effect: the inertia M already holds the centre "
                "of gravity and D1 follows from M (docs/theory.md sec. 2.1); give a custom "
                "vessel's M for another centre of gravity")
        if self.M is not None:
            M = _normalized(_finite_matrix(self.M, "M"))
            if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
                raise ValueError("M must be symmetric")
            ev = np.linalg.eigvalsh(0.5 * (M + M.T))
            if ev.min() <= 0:
                raise ValueError("M must be positive definite")
            if ev.max() / ev.min() > COND_MAX:
                raise ValueError(f"M has condition number {ev.max() / ev.min():.3g}; "
                                 f"expected at most {COND_MAX:g} (its inverse is used at "
                                 "every step)")
        if self.B_u is not None:
            B = _normalized(_finite_matrix(self.B_u, "B_u"))
            if np.linalg.matrix_rank(B) < 3:
                raise ValueError("B_u must be invertible (rank 3)")
        if self.tau_max is not None and min(self.tau_max) <= 0:
            raise ValueError("tau_max entries must be > 0")
        n = len(self.uncertainty)
        if 2 ** n > MAX_CORNERS:
            raise ValueError(
                f"uncertainty: {n} scalars give 2^{n} = {2 ** n} box corners, i.e. "
                f"{2 ** (n + 1)} vertex LMIs of C.2 and C.3 (about {2 ** (n + 1) * 0.05:.3g} "
                f"s and {2 ** (n + 1) * 2e-3:.3g} GB to solve); expected at most "
                f"{MAX_CORNERS} corners ({MAX_CORNERS.bit_length() - 1} scalars)")
        m = sum(u.M_coef is not None for u in self.uncertainty)
        if m > MAX_INERTIA_SCALARS:
            raise ValueError(
                f"uncertainty: {m} scalars enter M; expected at most {MAX_INERTIA_SCALARS} "
                "(each adds descriptor blocks at every corner: the LMIs grow as 2^n n^2)")
        return self


# --------------------------------------------------------------------------- path
class StraightPath(_Frozen):
    type: Literal["straight"]
    start: Vec2 = (0.0, 0.0)
    """Start point [m], NED (north, east)."""
    heading: Angle = 0.0
    """Course of the line [rad] (``heading_deg`` in YAML)."""
    length: Annotated[float, Field(ge=1, le=DOMAIN, allow_inf_nan=False)] = 5000.0
    """Length [m]; the target stops at the end."""


class CirclePath(_Frozen):
    type: Literal["circle"]
    center: Vec2 = (0.0, 0.0)
    """Centre [m], NED."""
    radius: Radius
    """Radius [m] (the supply vessel: at least half its length, 38.1 m)."""
    direction: Literal["cw", "ccw"] = "cw"
    """``cw``: clockwise seen from above (positive yaw rate in NED)."""


class LawnmowerPath(_Frozen):
    type: Literal["lawnmower"]
    start: Vec2 = (0.0, 0.0)
    heading: Angle = 0.0
    """Course of the first track [rad]."""
    track_length: Annotated[float, Field(ge=1, le=DOMAIN, allow_inf_nan=False)]
    """Length of each straight track [m]."""
    spacing: Annotated[float, Field(ge=2 * MIN_RADIUS, le=DOMAIN, allow_inf_nan=False)]
    """Distance between tracks [m]; turns are half circles of radius spacing/2."""
    n_tracks: Annotated[int, Field(ge=1, le=1000)]
    side: Literal["starboard", "port"] = "starboard"
    """Side to which the survey steps."""


class WaypointPath(_Frozen):
    type: Literal["waypoints"]
    points: tuple[Vec2, ...]
    """Waypoints [m], NED; consecutive points distinct; at most 10000."""
    turn_radius: Radius
    """Radius of the circular fillet at each inner waypoint [m] (piecewise-constant
    curvature: lines and arcs, tangent-continuous). The fillets must fit their legs
    (checked when the path is built, :func:`pfctl.build.build`)."""

    @field_validator("points")
    @classmethod
    def _enough(cls, v):
        if len(v) < 2:
            raise ValueError("need at least 2 waypoints")
        if len(v) > 10_000:
            raise ValueError(f"{len(v)} waypoints; expected at most 10000")
        for i in range(1, len(v)):
            if tuple(v[i]) == tuple(v[i - 1]):
                raise ValueError(f"consecutive waypoints must be distinct "
                                 f"(points {i - 1} and {i} are both {list(v[i])})")
        return v


PathSpec = Annotated[
    Union[StraightPath, CirclePath, LawnmowerPath, WaypointPath], Field(discriminator="type")
]


Gain = Annotated[float, Field(ge=1e-6, le=GAIN_MAX, allow_inf_nan=False)]


# --------------------------------------------------------------------------- guidance
class GuidanceSpec(_Frozen):
    """Kinematic path-following law, paper Sec. 3.3 (corrected: docs/theory.md sec. 3)."""

    K1: Gain
    """Virtual-target gain [1/s]: ``s_dot = K1 s1 + ...``."""
    K2: Gain
    """Heading-error gain [1/s]."""
    theta_a: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]
    """Approach-angle amplitude [-], ``0 < theta_a <= 1`` (1: up to 90 deg)."""
    eps: Annotated[float, Field(ge=0.1, le=DOMAIN, allow_inf_nan=False)]
    """Approach-angle length scale [m]."""
    gamma: Annotated[float, Field(ge=1e-8, le=1e4, allow_inf_nan=False)] = 1.0
    """Heading weight in V [1/m^2]... V = s1^2/2 + y1^2/2 + (psi_F - delta)^2/(2 gamma);
    gamma = 1 is the paper."""
    u_d: PosSpeed
    """Desired surge speed [m/s] (the paper's u_0); supply vessel: at most 3 m/s."""
    v_d: Speed = 0.0
    """Desired sway speed [m/s]."""
    approach_sign: Literal["corrected", "paper"] = "corrected"
    """``corrected``: delta = -beta - asin(.); ``paper``: delta = +asin(.) - beta (drives
    the vessel away; kept to demonstrate the slip)."""


# --------------------------------------------------------------------------- design
class ParameterRange(_Frozen):
    min: PosSpeed
    """Smallest surge speed covered [m/s] (the paper assumes v_x0 > 0)."""
    max: PosSpeed
    """Largest surge speed covered [m/s]."""

    @model_validator(mode="after")
    def _order(self):
        if not self.min < self.max:
            raise ValueError(f"min must be < max, got min={self.min}, max={self.max}")
        return self


class InputBound(_Frozen):
    """Boyd et al. 1994, sec. 7.2.3: ``|u_n| <= fraction`` for velocity errors in a box."""

    fraction: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 0.5
    """Bound on the normalized feedback force ``|N^-1 K z|_2`` [-] (N = capacity)."""
    velocity_error: tuple[PosSpeed, PosSpeed,
                          Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]] = (
        0.5, 0.2, 0.01)
    """Half-widths of the velocity-error box the ellipsoid must contain [m/s, m/s, rad/s]."""


KzEntry = Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]


class KzSpec(_Frozen):
    mode: Literal["c3", "zero", "given"] = "c3"
    """``c3``: the Schur-complement LMI C.3, min trace; ``zero``: Kz = 0 (enough for the
    feedforward law); ``given``: the matrix below."""
    value: tuple[tuple[KzEntry, KzEntry, KzEntry], tuple[KzEntry, KzEntry, KzEntry],
                 tuple[KzEntry, KzEntry, KzEntry]] | None = None
    """Kz for ``given`` [1/s] (entries within +-1e6 1/s)."""
    scale: Annotated[float, Field(ge=0, le=1e3, allow_inf_nan=False)] = 1.0
    """Factor applied to the C.3 solution when it is used in the law [-]."""

    @model_validator(mode="after")
    def _given(self):
        if self.mode == "given" and self.value is None:
            raise ValueError("mode 'given' needs value")
        return self


class EnvelopeDesign(_Frozen):
    """Design for the envelope (docs/theory.md sec. 6.10): ``pfctl design`` picks
    ``guidance.eps`` (and ``guidance.gamma``) among the candidates for the largest
    certified cross-track start whose near-path cross-track decay rate
    ``theta_a V_d / eps`` is at least ``cross_track_decay``; the design and its embedded
    spec then use the picked values."""

    cross_track_decay: PosFloat
    """Required near-path cross-track decay rate ``theta_a V_d / eps`` [1/s]."""
    eps: tuple[PosFloat, ...] = (10.0, 20.0, 40.0, 80.0)
    """Candidate approach-angle lengths [m]."""
    gamma: tuple[PosFloat, ...] = ()
    """Candidate heading weights [1/m^2]; empty: ``guidance.gamma`` only."""

    @model_validator(mode="after")
    def _some(self):
        if not self.eps:
            raise ValueError("eps needs at least one candidate")
        return self


class ObserverSpec(_Frozen):
    """Current observer ``q_hat' = R(psi)[u, v] + V_hat + k1 (q - q_hat)``,
    ``V_hat' = k2 (q - q_hat)`` with ``k1 = 2 zeta w``, ``k2 = w^2`` (docs/theory.md
    sec. 9.5)."""

    bandwidth: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 0.05
    """Observer bandwidth ``w`` [1/s]: both poles at ``-w`` for ``zeta = 1``."""
    zeta: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0
    """Observer damping ``zeta`` [-] (the ultimate bound assumes 1, critical damping)."""


class BiasObserverSpec(_Frozen):
    """Body-frame force-bias observer of the ``feedforward_current`` law: on the law's own
    model ``M nu' = tau_cmd - D(u) nu + f``, ``nu_hat' = M^-1 (tau_cmd - D(u) nu + f_hat)
    + l1 (nu - nu_hat)``, ``f_hat' = l2 M (nu - nu_hat)``, ``l1 = 2 zeta w``, ``l2 = w^2``;
    the law subtracts the smoothly saturated ``S(f_hat)`` (docs/theory.md sec. 9.11)."""

    enabled: bool = True
    """False: the observer's states are frozen at ``nu_hat = nu(0)``, ``f_hat = 0`` and the
    law is that of sec. 9.2 (no integral action)."""
    bandwidth: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 0.2
    """Bandwidth ``w`` [1/s]: both poles of the error system at ``-w`` for ``zeta = 1``;
    well above the yaw rate on the path (a bias turning at ``r`` is left at ``2 r/w``)."""
    zeta: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0
    """Damping ``zeta`` [-]."""
    force_max: Annotated[float, Field(gt=0, le=0.8, allow_inf_nan=False)] = 0.3
    """Largest bias force covered, per axis, as a fraction of the force capacity
    ``tau_max`` [-]; the estimate the law uses is saturated smoothly below 1.2x this."""


class DesignSpec(_Frozen):
    parameter: ParameterRange
    objective: Literal["feasible", "max_decay", "input_bound"] = "max_decay"
    """``feasible``: decay >= decay_rate; ``max_decay``: largest decay rate under the
    input bound (bisection); ``input_bound``: decay_rate with the smallest input bound."""
    decay_rate: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 0.005
    """Required decay rate alpha [1/s] for ``feasible`` and ``input_bound``."""
    max_decay_upper: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    """Upper end of the bisection for ``max_decay`` [1/s]."""
    bisection_tol: Annotated[float, Field(ge=1e-6, le=1, allow_inf_nan=False)] = 1e-4
    """Absolute tolerance of the bisection on alpha [1/s]; at least 1e-6 (the LMI margins
    resolve alpha no finer; it bounds the bisection to log2(upper/tol) <= 27 solves)."""
    input_bound: InputBound = Field(default_factory=defaults(InputBound))
    mu: Annotated[float, Field(ge=1e-4, le=1e8, allow_inf_nan=False)] = 1.0
    """Weight of the velocity error in V1 = V + mu z^T P z [m^2] (P is normalized so that
    z^T P z <= 1 on the velocity-error box); 1 is the paper."""
    kz: KzSpec = Field(default_factory=defaults(KzSpec))
    R_y: Length = 1000.0
    """Cross-track region of C.1 [m]: W <= -b1 |x|^2 holds for |y1| <= R_y."""
    R_s: Length = 100.0
    """Along-track region [m] used for the bound on delta_dot in b3."""
    margin: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 1e-6
    """Required strictness of each LMI after the SI recheck [-] (normalized eigenvalue)."""
    envelope: EnvelopeDesign | None = None
    """Design for the certified envelope (picks ``guidance.eps``, ``gamma``); none: the
    guidance as given."""
    current_max: Annotated[float, Field(gt=0, le=1.5, allow_inf_nan=False)] = 0.5
    """Largest ocean current the ``feedforward_current`` law is certified for, ``r0``
    [m/s]; its estimate is smoothly saturated to ``|V_c| < r1 = 1.2 r0`` (docs/theory.md
    sec. 9.4). Must stay below the water speed ``u_d / 1.2`` (the crab angle)."""
    current_rate_max: Annotated[float, Field(ge=0, le=0.1, allow_inf_nan=False)] = 0.0
    """Bound on the current's rate ``|V_c'|`` [m/s^2] for which verify reports the ultimate
    bound of the ``feedforward_current`` law (sec. 9.6); 0: constant currents only."""
    observer: ObserverSpec = Field(default_factory=defaults(ObserverSpec))
    """The current observer of the ``feedforward_current`` law."""
    bias_observer: BiasObserverSpec = Field(default_factory=defaults(BiasObserverSpec))
    """The force-bias observer (integral action of the velocity loop) of the
    ``feedforward_current`` law (docs/theory.md sec. 9.11)."""


class VerifySpec(_Frozen):
    grid_points: Annotated[int, Field(ge=2, le=1_000_000)] = 1001
    """Grid points per scheduled parameter for C.2 and C.3."""
    q_points: Annotated[int, Field(ge=2, le=1001)] = 5
    """Grid points per uncertain scalar (evenly spaced, corners included) when some
    scalar enters ``M``. When none does, every scalar is checked at its corners, which
    suffice: C.2 and C.3 are convex in ``F``, and ``F`` is then affine in them."""
    samples: Annotated[int, Field(ge=10, le=1_000_000)] = 20000
    """Random states for C.1 and the identity V_dot = W + L z."""
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    """Seed of the random samples (numpy ``default_rng``: a non-negative integer)."""
    rtol: Annotated[float, Field(ge=RTOL_MIN, le=1, allow_inf_nan=False)] = 1e-6
    """Relative tolerance on V1dot <= 0 along the trajectory (of the largest term)."""
    derivative_rtol: Annotated[float, Field(ge=1e-9, le=1, allow_inf_nan=False)] = 2e-2
    """Tolerance for recorded V1dot against the numerical derivative of V1."""
    envelope: bool = True
    """Compute the certified operating envelope {V1 <= c} (docs/theory.md sec. 6.10), recheck
    it on ``samples`` boundary and interior states and check the run inside it."""
    envelope_samples: Annotated[int, Field(ge=10, le=10_000_000)] = 20000
    """Random states per kind (boundary, interior) and path curvature of the envelope's
    solver-free recheck."""
    envelope_grid: Annotated[int, Field(ge=11, le=161)] = 41
    """Grid nodes per axis of the envelope's thrust bound (a finer grid certifies a
    slightly larger level; the time grows with its cube)."""




class Spec(_Frozen):
    """A whole study."""

    vessel: VesselSpec = Field(default_factory=defaults(VesselSpec))
    path: PathSpec
    guidance: GuidanceSpec
    design: DesignSpec
    simulation: SimulationSpec = Field(default_factory=defaults(SimulationSpec))
    verify: VerifySpec = Field(default_factory=defaults(VerifySpec))

    @model_validator(mode="after")
    def _consistent(self):
        g, d = self.guidance, self.design
        if not d.parameter.min <= g.u_d <= d.parameter.max:
            raise ValueError(
                f"guidance.u_d = {g.u_d} must lie in design.parameter "
                f"[{d.parameter.min}, {d.parameter.max}]")
        if math.hypot(g.u_d, g.v_d) <= 0:
            raise ValueError("desired speed must be > 0")
        unc = self.vessel.uncertainty
        q = self.simulation.plant.q
        if q is not None and len(q) != len(unc):
            raise ValueError(f"simulation.plant.q has {len(q)} value(s); expected one per "
                             f"vessel.uncertainty scalar ({len(unc)})")
        if (self.simulation.law == "feedforward_current"
                and 1.2 * d.current_max >= math.hypot(g.u_d, g.v_d)):
            raise ValueError(
                f"design.current_max = {d.current_max} m/s: the saturated estimate (up to "
                f"1.2 current_max) must stay below the desired speed "
                f"{math.hypot(g.u_d, g.v_d):g} m/s (the crab angle asin(c_y/V_d))")
        self._ranges()
        per_q = self.verify.q_points if any(u.M_coef is not None for u in unc) else 2
        n = self.verify.grid_points * per_q ** len(unc)
        if n > MAX_GRID:
            raise ValueError(
                f"the verify grid would have {n} points (verify.grid_points x "
                f"verify.q_points^{len(unc)}); expected at most {MAX_GRID}: lower "
                "verify.grid_points or verify.q_points")
        return self

    def _ranges(self) -> None:
        """The combinations of :data:`COMBINATIONS` (:func:`~pfctl.ranges.check_combinations`)."""
        check_combinations(self)

