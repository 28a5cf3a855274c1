"""Paths parameterized by arc length ``s`` [m]: lines and circular arcs.

Frame: NED, x north, y east, heading ``psi_c`` [rad] from north, positive clockwise seen
from above. Curvature ``kappa = d psi_c / ds`` [1/m] is positive for a clockwise
(starboard) turn. Every path here is a chain of lines and arcs joined with a continuous
tangent, so the curvature is piecewise constant: ``dcurvature`` is zero inside each
segment and the jumps sit at the joints (stated in docs/theory.md).

All evaluators accept scalars or arrays of ``s``. Open paths clamp ``s`` to
``[0, length]``; closed paths wrap it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the geometry does not need the spec at run time
    from .spec import PathSpec


@dataclass(frozen=True)
class Path:
    """A tangent-continuous chain of segments.

    Arrays (one entry per segment): ``s0`` start arc length [m], ``seg_len`` [m],
    ``x0, y0`` start point [m], ``h0`` start heading [rad], ``k`` curvature [1/m].
    """

    s0: np.ndarray
    seg_len: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    h0: np.ndarray
    k: np.ndarray
    closed: bool

    @property
    def length(self) -> float:
        return float(self.s0[-1] + self.seg_len[-1])

    @property
    def max_curvature(self) -> float:
        return float(np.max(np.abs(self.k)))

    def wrap(self, s):
        """Arc length brought into ``[0, length]`` (wrapped if closed, clamped if open)."""
        s = np.asarray(s, dtype=float)
        if self.closed:
            return np.mod(s, self.length)
        return np.clip(s, 0.0, self.length)

    def _locate(self, s):
        s = self.wrap(s)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.s0) - 1)
        return i, s - self.s0[i]

    def heading(self, s):
        """``psi_c(s)`` [rad], not wrapped (continuous along the path)."""
        i, sig = self._locate(s)
        return self.h0[i] + self.k[i] * sig

    @property
    def total_turning(self) -> float:
        """``Theta = psi_c(length) - psi_c(0)`` [rad]: the heading gained over one pass
        (``+-2 pi`` for a circle)."""
        return float(self.h0[-1] + self.k[-1] * self.seg_len[-1] - self.h0[0])

    def heading_lift(self, s):
        """The continuous tangent heading along the unwrapped arc length [rad].

        ``psi_c^lift(s) = psi_c(0) + int_0^s kappa``: ``heading(s)`` on an open path; on a
        closed path ``heading(s - n length) + n Theta`` with ``n = floor(s / length)``
        (computed from the same ``n``, so that it is continuous at every ``s = n length``;
        docs/theory.md sec. 3.5). ``d psi_c^lift / ds = kappa(s)``.
        """
        if not self.closed:
            return self.heading(s)
        s = np.asarray(s, dtype=float)
        n = np.floor(s / self.length)
        sw = s - n * self.length  # in [0, length] up to round-off; not wrapped again
        i = np.clip(np.searchsorted(self.s0, sw, side="right") - 1, 0, len(self.s0) - 1)
        return self.h0[i] + self.k[i] * (sw - self.s0[i]) + n * self.total_turning

    def curvature(self, s):
        """``kappa(s)`` [1/m]."""
        i, _ = self._locate(s)
        return self.k[i] + 0.0 * np.asarray(s, float)

    def dcurvature(self, s):
        """``d kappa / ds`` [1/m^2]: zero inside every segment (piecewise-constant kappa)."""
        return 0.0 * np.asarray(s, dtype=float)

    def point(self, s):
        """Point ``p(s)`` [m] as an array of shape ``s.shape + (2,)``."""
        i, sig = self._locate(s)
        h0, k = self.h0[i], self.k[i]
        # (sin(h0 + k sig) - sin h0)/k written so that k -> 0 is exact.
        half = 0.5 * k * sig
        sinc = np.sinc(half / np.pi)  # sin(half)/half
        mid = h0 + half
        dx = sig * sinc * np.cos(mid)
        dy = sig * sinc * np.sin(mid)
        return np.stack([self.x0[i] + dx, self.y0[i] + dy], axis=-1)

    def closest(self, xy, resolution: float = 1.0):
        """Arc length of the path point closest to ``xy`` [m]: ``xy`` (2,) -> float,
        (k, 2) -> (k,) (each point on its own; the same grid and refinement)."""
        xy = np.asarray(xy, float)
        one = xy.ndim == 1
        pts = xy.reshape(-1, 2)
        n = int(min(max(self.length / resolution, 200), 200_000))
        s = np.linspace(0.0, self.length, n + 1)
        P = self.point(s)
        j = np.array([int(np.argmin(np.sum((P - p) ** 2, axis=-1))) for p in pts], int)
        lo, hi = s[np.maximum(j - 1, 0)], s[np.minimum(j + 1, n)]
        k = len(pts)
        both = np.concatenate([pts, pts])
        for _ in range(60):  # golden-section refinement on the bracket
            a = hi - 0.618033988749895 * (hi - lo)
            b = lo + 0.618033988749895 * (hi - lo)
            # both probes in one evaluation (elementwise: the same numbers as two calls)
            f = np.sum((self.point(np.concatenate([a, b])) - both) ** 2, axis=-1)
            left = f[:k] < f[k:]
            hi = np.where(left, b, hi)
            lo = np.where(left, lo, a)
        out = 0.5 * (lo + hi)
        return float(out[0]) if one else out


def _chain(pieces, x0, y0, h0, closed=False) -> Path:
    """Build a path from ``[(length, curvature), ...]`` starting at (x0, y0, h0)."""
    s0: list[float] = []
    L: list[float] = []
    X: list[float] = []
    Y: list[float] = []
    H: list[float] = []
    K: list[float] = []
    s, x, y, h = 0.0, float(x0), float(y0), float(h0)
    for length, k in pieces:
        if length <= 0:
            continue
        for acc, v in ((s0, s), (L, length), (X, x), (Y, y), (H, h), (K, k)):
            acc.append(v)
        half = 0.5 * k * length
        sinc = np.sinc(half / np.pi)
        x += length * sinc * np.cos(h + half)
        y += length * sinc * np.sin(h + half)
        h += k * length
        s += length
    arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    return Path(arr(s0), arr(L), arr(X), arr(Y), arr(H), arr(K), closed)


def straight(start=(0.0, 0.0), heading=0.0, length=5000.0) -> Path:
    return _chain([(length, 0.0)], start[0], start[1], heading)


def circle(center=(0.0, 0.0), radius=300.0, direction="cw") -> Path:
    """Closed circle starting at its northernmost point... for ``cw`` heading east."""
    k = 1.0 / radius if direction == "cw" else -1.0 / radius
    x0, y0 = center[0] + radius, center[1]
    h0 = np.pi / 2 if direction == "cw" else -np.pi / 2
    return _chain([(2 * np.pi * radius, k)], x0, y0, h0, closed=True)


def lawnmower(start, heading, track_length, spacing, n_tracks, side="starboard") -> Path:
    """Parallel tracks joined by half-circle turns of radius ``spacing / 2``."""
    R = 0.5 * spacing
    sgn = 1.0 if side == "starboard" else -1.0
    pieces = []
    for i in range(n_tracks):
        pieces.append((track_length, 0.0))
        if i < n_tracks - 1:
            pieces.append((np.pi * R, sgn / R))
            sgn = -sgn
    return _chain(pieces, start[0], start[1], heading)


def waypoints(points, turn_radius) -> Path:
    """Straight legs between waypoints with circular fillets of ``turn_radius``.

    Raises ValueError when two waypoints coincide or a fillet does not fit its legs.
    """
    P = np.asarray(points, dtype=float)
    legs = np.diff(P, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    if np.any(lengths <= 0):
        raise ValueError("consecutive waypoints must be distinct")
    courses = np.arctan2(legs[:, 1], legs[:, 0])
    turn = np.angle(np.exp(1j * np.diff(courses)))  # signed, in (-pi, pi]
    if np.any(np.abs(np.abs(turn) - np.pi) < 1e-9):
        raise ValueError("a waypoint turns back on its leg (180 deg); no fillet exists")
    d = turn_radius * np.tan(np.abs(turn) / 2)  # tangent length of each fillet
    used = np.zeros_like(lengths)
    used[:-1] += d
    used[1:] += d
    if np.any(used > lengths + 1e-9):
        bad = int(np.argmax(used - lengths))
        raise ValueError(f"turn_radius too large: fillets do not fit leg {bad} "
                         f"(length {lengths[bad]:.1f} m, needs {used[bad]:.1f} m)")
    pieces = []
    for i in range(len(lengths)):
        start_cut = d[i - 1] if i > 0 else 0.0
        end_cut = d[i] if i < len(turn) else 0.0
        pieces.append((lengths[i] - start_cut - end_cut, 0.0))
        if i < len(turn) and abs(turn[i]) > 0:
            pieces.append((turn_radius * abs(turn[i]), np.sign(turn[i]) / turn_radius))
    return _chain(pieces, P[0, 0], P[0, 1], courses[0])


def from_spec(spec: PathSpec) -> Path:
    """Build the path a spec's ``path`` section describes (dispatch on its ``type``).

    Raises ValueError for waypoints whose fillets do not fit (see :func:`waypoints`);
    :func:`pfctl.build.build_path` turns that into a SpecError at ``path``.
    """
    if spec.type == "straight":
        return straight(spec.start, spec.heading, spec.length)
    if spec.type == "circle":
        return circle(spec.center, spec.radius, spec.direction)
    if spec.type == "lawnmower":
        return lawnmower(spec.start, spec.heading, spec.track_length, spec.spacing,
                         spec.n_tracks, spec.side)
    if spec.type == "waypoints":
        return waypoints(spec.points, spec.turn_radius)
    raise TypeError(f"unknown path type {spec.type!r}")
