"""The result of a run: a frozen :class:`Trajectory`, its integrator statistics and the
run-status vocabulary; and :func:`record`, which evaluates every recorded signal.

One place for the names that the simulation, the files (``sim.h5``, :mod:`pfctl.io.hdf5`),
verification and the studies share: :data:`SIGNALS` (the recorded datasets, in file
order), :data:`EVENT_NAMES` (the terminal events of a run) and :func:`event_outcome`
(event -> status and message). Statuses are :class:`RunStatus` members, ``str``
subclasses whose values are the strings the files and tables have always held. No I/O.
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field, fields

import numpy as np

CURRENT_SIGNALS = ("q_hat", "Vc_hat", "Vc_used", "Vc", "V_T", "V_T_dot")
"""The signals only the current-compensating law (``feedforward_current``) records."""
SIGNALS = ("t", "eta", "nu", "s", "xc", "path_xy", "path_heading", "errors", "delta", "r_c",
           "tau_cmd", "tau", "thrust", "thrust_cmd", "V1", "V1dot", "phi", "z", "saturated",
           *CURRENT_SIGNALS)
"""Every recorded signal, one row per output sample (the datasets of ``/sim``)."""

SAMPLE_SIGNALS = ("t_samples", "tau_held", "V1_samples", "y1_samples")
"""The signals of a sampled run (``simulation.sample_time > 0``), one row per sample
instant ``t_k`` instead of per output sample: ``t_samples`` (K,) [s], ``tau_held`` (K, 3)
the allocated force computed at ``t_k`` and applied on ``[t_k + d, t_{k+1} + d)`` [N, N,
N m], ``V1_samples`` (K,) ``V1`` at ``t_k`` [m^2] (NaN for the baseline), ``y1_samples``
(K,) the cross-track error at ``t_k`` [m]."""

EVENT_NAMES = ("cross_track_limit", "speed_limit", "non_finite", "path_end")
"""The terminal events of a run, in the order the integrators check them."""


class RunStatus(str, enum.Enum):
    """How a run ended (``enum.StrEnum``-compatible: ``str(s)`` and JSON give the value)."""

    COMPLETED = "completed"
    """Reached ``t_final``, or the target reached the end of an open path."""
    DIVERGED = "diverged"
    """A limit event (``|y1|``, ``|nu|``, non-finite state), also at ``t = 0``."""
    FAILED = "failed"
    """The integrator gave up (step budget, step-size underflow): the trajectory is
    partial (``sim.h5`` attribute ``partial = True``)."""

    def __str__(self) -> str:
        return self.value


class RhsKind(str, enum.Enum):
    """Which right-hand side a run integrated (recorded in :class:`IntegratorStats`)."""

    KERNEL = "kernel"
    """The scalar kernel of :mod:`pfctl.kernel`."""
    REFERENCE = "reference"
    """The vectorized reference :meth:`pfctl.closedloop.ClosedLoop.rhs` (one row)."""
    BATCHED = "batched"
    """The vectorized reference on many rows at once (:func:`pfctl.ode.dopri5_rows`)."""
    COMPILED = "compiled"
    """The compiled kernel and integrator on many rows (:func:`pfctl.ode_jit.dopri5_rows`)."""

    def __str__(self) -> str:
        return self.value


def event_outcome(name: str, t_end: float, sim) -> tuple[RunStatus, str]:
    """``(status, message)`` of a run ended by the terminal event ``name`` at ``t_end``
    [s]; ``sim`` is the spec's ``simulation`` section (for the limits in the message)."""
    if name == "path_end":
        return RunStatus.COMPLETED, f"target reached the end of the path at {t_end:.1f} s"
    what = {"cross_track_limit": f"|y1| exceeded {sim.max_cross_track:g} m",
            "speed_limit": f"|nu| exceeded {sim.max_speed:g} m/s",
            "non_finite": "state became non-finite"}[name]
    return RunStatus.DIVERGED, f"{what} at t = {t_end:.2f} s"


@dataclass(frozen=True)
class IntegratorStats:
    """What the integrator did: written to ``sim.h5`` as ``integrator_<name>`` attributes
    (``rhs``, ``kernel_fallbacks`` and ``batch_size`` only where they apply)."""

    method: str
    nfev: int
    """Right-hand-side evaluations (of one row)."""
    njev: int
    nlu: int
    wall_time: float
    """[s]; a batch's wall time divided by its size."""
    rtol: float
    atol: float
    t_end: float
    """Time the run ended [s]."""
    batch_size: int | None = None
    """Rows integrated together (None: a single run)."""
    rhs: RhsKind | None = None
    """Which right-hand side was integrated."""

    def as_attrs(self) -> dict:
        """``{"integrator_<name>": value}`` with plain Python values (HDF5 attributes)."""
        out = {}
        for k, v in asdict(self).items():
            if v is None:
                continue
            out[f"integrator_{k}"] = v.value if isinstance(v, enum.Enum) else v
        return out


@dataclass(frozen=True)
class Trajectory:
    """A simulated run sampled at the output rate; arrays share the leading time axis.

    Signals (see :data:`SIGNALS`): ``t`` [s]; ``eta`` (n, 3) [m, m, rad]; ``nu`` (n, 3)
    [m/s, m/s, rad/s]; ``s`` [m]; ``xc`` (n, n_xc) the controller's states (``s`` first,
    then the heading branch ``k0``, a constant, then any internal states; the exported
    controller's ``xc``); ``path_xy`` (n, 2) [m]; ``path_heading`` [rad]; ``errors`` (n, 3)
    ``(s1, y1, psi_f)`` [m, m, rad] (``psi_f`` the continuous lift, not wrapped); ``delta``
    [rad]; ``r_c`` [rad/s]; ``tau_cmd``, ``tau`` (n, 3) [N, N, N m]; ``thrust``,
    ``thrust_cmd`` (n, n_thr) [N]; ``V1`` [m^2], ``V1dot`` [m^2/s]; ``phi``, ``z`` (n, 3);
    ``saturated`` (n,) bool. The current law only (:data:`CURRENT_SIGNALS`, else None):
    ``q_hat`` (n, 2) [m] and ``Vc_hat`` (n, 2) [m/s] the observer's states, ``Vc_used``
    (n, 2) [m/s] the saturated estimate the law uses, ``Vc`` (n, 2) [m/s] the true current,
    ``V_T`` [m^2] and ``V_T_dot`` [m^2/s] the certificate ``V1 + beta W_o`` and its exact
    rate.
    A file written by an older pfctl may lack ``xc``, ``thrust_cmd``, ``phi``, ``z`` and
    ``saturated`` (None here). ``traj["name"]`` reads a signal, ``traj.data`` gives them
    all as a dict and ``traj.attrs`` the flat attribute dict of ``sim.h5``.
    """

    t: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    s: np.ndarray
    xc: np.ndarray | None
    path_xy: np.ndarray
    path_heading: np.ndarray
    errors: np.ndarray
    delta: np.ndarray
    r_c: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    thrust: np.ndarray
    thrust_cmd: np.ndarray | None = None
    V1: np.ndarray | None = None
    V1dot: np.ndarray | None = None
    phi: np.ndarray | None = None
    z: np.ndarray | None = None
    saturated: np.ndarray | None = None
    q_hat: np.ndarray | None = None
    Vc_hat: np.ndarray | None = None
    Vc_used: np.ndarray | None = None
    Vc: np.ndarray | None = None
    V_T: np.ndarray | None = None
    V_T_dot: np.ndarray | None = None
    t_samples: np.ndarray | None = None
    """Sample instants of a sampled run (:data:`SAMPLE_SIGNALS`); None: continuous."""
    tau_held: np.ndarray | None = None
    V1_samples: np.ndarray | None = None
    y1_samples: np.ndarray | None = None
    status: RunStatus = RunStatus.COMPLETED
    message: str = ""
    stats: IntegratorStats | None = None
    meta: dict = field(default_factory=dict)
    """The other run attributes: ``law``, ``plant``, ``t_final``, ``output_rate``,
    ``tau_max``, ``thrust_max``, ``controller`` and, read back, the file's own
    (``format``, ``spec_sha256``, ...)."""
    extra: dict = field(default_factory=dict)
    """Datasets of a file that are not in :data:`SIGNALS` (kept, not interpreted)."""

    def __getitem__(self, key: str) -> np.ndarray:
        if key in _SIGNAL_SET or key in SAMPLE_SIGNALS:
            v = getattr(self, key)
            if v is not None:
                return v
        elif key in self.extra:
            return self.extra[key]
        raise KeyError(key)

    def __contains__(self, key) -> bool:
        return ((key in _SIGNAL_SET or key in SAMPLE_SIGNALS)
                and getattr(self, key) is not None) or key in self.extra

    @property
    def data(self) -> dict:
        """Every present signal (and extra dataset) as a new dict, in file order."""
        d = {k: getattr(self, k) for k in SIGNALS + SAMPLE_SIGNALS
             if getattr(self, k) is not None}
        d.update(self.extra)
        return d

    @property
    def attrs(self) -> dict:
        """The flat attributes of ``sim.h5``: ``meta``, ``status``, ``message`` and the
        ``integrator_*`` statistics, as plain Python values."""
        out = dict(self.meta)
        out.update(status=str(self.status), message=self.message)
        if self.stats is not None:
            out.update(self.stats.as_attrs())
        return out

    @classmethod
    def from_mapping(cls, data: dict, attrs: dict) -> Trajectory:
        """A trajectory from datasets and flat attributes (as :func:`pfctl.io.hdf5.read_sim`
        reads them); ``integrator_*`` attributes become :class:`IntegratorStats` when
        complete, else stay in ``meta``."""
        sig = {k: v for k, v in data.items() if k in _SIGNAL_SET or k in SAMPLE_SIGNALS}
        sig.setdefault("xc", None)
        extra = {k: v for k, v in data.items()
                 if k not in _SIGNAL_SET and k not in SAMPLE_SIGNALS}
        meta = {k: v for k, v in attrs.items() if k not in ("status", "message")}
        stats = None
        given = {k[len("integrator_"):]: v for k, v in attrs.items()
                 if k.startswith("integrator_")}
        names = {f.name for f in fields(IntegratorStats)}
        required = {f.name for f in fields(IntegratorStats) if f.default is not None
                    and f.name not in ("batch_size", "rhs")}
        if required <= set(given) and set(given) <= names:
            if "rhs" in given:
                given["rhs"] = RhsKind(given["rhs"])
            stats = IntegratorStats(**given)
            meta = {k: v for k, v in meta.items() if not k.startswith("integrator_")}
        st = attrs.get("status", RunStatus.COMPLETED.value)
        status = RunStatus(st) if st in _STATUS_VALUES else st
        return cls(**sig, status=status, message=str(attrs.get("message", "")),
                   stats=stats, meta=meta, extra=extra)


_SIGNAL_SET = frozenset(SIGNALS)
_STATUS_VALUES = frozenset(s.value for s in RunStatus)


# --------------------------------------------------------------------------- recording
def record(loop, runs, held=None) -> list[dict]:
    """Every signal of :data:`SIGNALS` for each run, evaluated (not integrated) in one
    vectorized pass over all samples of all runs.

    ``loop`` is a :class:`pfctl.closedloop.ClosedLoop` with one plant row per run (or one
    row for all); ``runs`` a list of ``(t, X)`` with ``X`` (n_samples, n_states).
    Returns one dict of signals per run (the keyword arguments of :class:`Trajectory`).
    ``held``: for a sampled run (one run), the command acting at each sample of ``X``,
    ``(tau_cmd (n, 3), s_dot (n,), xi_dot (n, n_xi) or None)``: the signals are then those
    of the sampled loop (:meth:`pfctl.closedloop.ClosedLoop.evaluate_held`; ``V1dot`` is
    the rate along the sampled motion).
    """
    lengths = [len(r[0]) for r in runs]
    nthr = loop.allocator.thrusters.n if loop.allocator is not None else 0
    total = int(sum(lengths))
    has_current = getattr(loop, "current_law", None) is not None
    if total == 0:
        return [_empty_record(nthr, len(loop.ix_xc) + 1, has_current) for _ in runs]
    ix_s = 6
    rows = np.repeat(np.arange(len(runs)), lengths)
    if loop.rows.n == 1:
        rows = np.zeros(total, int)
    X = np.concatenate([np.asarray(r[1], float) for r in runs if len(r[0])], axis=0)
    with np.errstate(all="ignore"):
        sub = loop.take(rows)
        sig = sub.evaluate(X) if held is None else sub.evaluate_held(X, *held)
        V1, V1dot = sub.V1_and_rate(sig)
    if nthr:
        sat = loop.allocator.saturated(sig["f_cmd"], rtol=1e-6)
    else:
        sat = np.any(np.abs(sig["tau_cmd"]) >= loop.vessel.tau_max, axis=1)
    s = X[:, ix_s]
    ixc = loop.ix_xc  # s, then the heading branch k0 (a constant, not in X), the others
    xc = np.column_stack([X[:, ixc[:1]], sub.rows.heading_branch, X[:, ixc[1:]]])
    full = dict(
        eta=X[:, 0:3], nu=X[:, 3:6], s=s, xc=xc, path_xy=loop.path.point(s),
        path_heading=sig["psi_c"] + 0.0 * s,
        errors=np.stack([sig["s1"], sig["y1"], sig["psi_f"]], axis=-1),
        delta=sig["delta"] + 0.0 * s, r_c=sig["kappa"] * sig["s_dot_applied"],
        tau_cmd=sig["tau_cmd"], tau=sig["tau"],
        thrust=sig["f"] if nthr else np.empty((total, 0)),
        thrust_cmd=sig["f_cmd"] if nthr else np.empty((total, 0)),
        V1=V1, V1dot=V1dot, phi=sig["phi"], z=sig["z"], saturated=sat)
    if has_current:
        with np.errstate(all="ignore"):
            full.update(sub.current_signals(sig, X, V1, V1dot))
    out, i0 = [], 0
    for r, m in zip(runs, lengths):
        d = {"t": np.asarray(r[0], float)}
        for k in SIGNALS[1:]:
            if k in full:
                d[k] = np.array(full[k][i0:i0 + m])
        out.append(d)
        i0 += m
    return out


def _empty_record(nthr: int, nxc: int, has_current: bool = False) -> dict:
    shapes = dict(t=(), eta=(3,), nu=(3,), s=(), xc=(nxc,), path_xy=(2,), path_heading=(),
                  errors=(3,), delta=(), r_c=(), tau_cmd=(3,), tau=(3,), thrust=(nthr,),
                  thrust_cmd=(nthr,), V1=(), V1dot=(), phi=(3,), z=(3,), saturated=(),
                  q_hat=(2,), Vc_hat=(2,), Vc_used=(2,), Vc=(2,), V_T=(), V_T_dot=())
    d = {k: np.empty((0,) + shapes[k]) for k in SIGNALS
         if has_current or k not in CURRENT_SIGNALS}
    d["saturated"] = np.zeros(0, bool)
    return d
