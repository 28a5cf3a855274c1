"""Evaluate an exported pfctl controller (``pfctl export --format json``) with numpy alone.

An independent second implementation of the law: it imports nothing from pfctl and reads
every number from the JSON, following the rules the JSON states (docs/export.md). It is the
test oracle for the generated C code, and is itself tested against pfctl's
:meth:`pfctl.control.Controller.command`. ``phi_dot`` is the exact total derivative of
``r_d`` along the measured ``nu``, written out by the chain rule (no dual numbers).

Glossary: ``eta = [x, y, psi]`` NED [m, m, rad]; ``nu = [u, v, r]`` body-fixed, through
the water [m/s, m/s, rad/s], ``psi`` the continuous (never wrapped) heading; ``xc = [s,
k0]`` the virtual target's arc length [m] and the heading branch (a constant) (law
``feedforward_current``: ``xc = [s, k0, q_hat_x, q_hat_y, V_hat_x, V_hat_y, nu_hat (3),
b_hat (3)]``, the current observer's position [m] and current estimate [m/s] after them,
then the force-bias observer's velocity and body-frame bias ``b_hat = M^-1 f_hat``; its
crab-angle ``r_d`` is differentiated by forward-mode dual numbers, :class:`_D`, and
:meth:`step` advances both observers by the matrix exponential of their linear equations,
by scaling and squaring);
``tau = [X, Y, N]`` [N, N, N m] before allocation. Every function is vectorized over
leading axes. Codes as in ``pfctl_controller.h``.

Example::

    from pfctl.runtime import ExportedController
    ctrl = ExportedController.load("results/paper_circle/export/json/pfctl_controller.json")
    tau, xc_dot, code = ctrl.law(eta, nu, xc)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT = "pfctl-controller/1"
OK, SPEED_RANGE, OUTSIDE_REGION, NONFINITE, BAD_STEP = 0, 1, 2, 4, 8


def _sinc(x):
    """``sin(x)/x`` and its derivative, series below 1e-4."""
    small = np.abs(x) < 1e-4
    safe = np.where(small, 1.0, x)
    f = np.where(small, 1.0 - x * x / 6.0, np.sin(safe) / safe)
    df = np.where(small, -x / 3.0 + x**3 / 30.0,
                  (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    return f, df


class _D:
    """Forward-mode dual number ``v + d eps`` (numpy arrays)."""

    __array_ufunc__ = None  # numpy arrays defer to the reflected operators below

    def __init__(self, v, d=0.0):
        self.v, self.d = np.asarray(v, float), np.asarray(d, float) + 0.0 * np.asarray(v)

    @staticmethod
    def of(x):
        return x if isinstance(x, _D) else _D(x, 0.0)

    def __add__(self, o):
        o = _D.of(o)
        return _D(self.v + o.v, self.d + o.d)

    __radd__ = __add__

    def __sub__(self, o):
        o = _D.of(o)
        return _D(self.v - o.v, self.d - o.d)

    def __rsub__(self, o):
        return _D.of(o) - self

    def __neg__(self):
        return _D(-self.v, -self.d)

    def __mul__(self, o):
        o = _D.of(o)
        return _D(self.v * o.v, self.d * o.v + self.v * o.d)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = _D.of(o)
        return _D(self.v / o.v, (self.d * o.v - self.v * o.d) / (o.v * o.v))

    def __rtruediv__(self, o):
        return _D.of(o) / self


def _dsin(a):
    return _D(np.sin(a.v), np.cos(a.v) * a.d)


def _dcos(a):
    return _D(np.cos(a.v), -np.sin(a.v) * a.d)


def _dsqrt(a):
    r = np.sqrt(a.v)
    return _D(r, 0.5 * a.d / r)


def _expm(A, terms: int = 24):
    """``e^A`` of a small matrix by scaling and squaring of the Taylor series."""
    n = max(0, int(np.ceil(np.log2(max(np.abs(A).sum(axis=1).max(), 1e-300)))) + 1)
    B = A / 2.0**n
    E, T = np.eye(len(A)), np.eye(len(A))
    for k in range(1, terms):
        T = T @ B / k
        E = E + T
    for _ in range(n):
        E = E @ E
    return E


@dataclass(frozen=True)
class ExportedController:
    """The law of one exported controller; ``doc`` is the parsed JSON."""

    doc: dict

    @classmethod
    def load(cls, path) -> ExportedController:
        return cls.from_text(Path(path).read_text(encoding="utf-8"))

    @classmethod
    def from_text(cls, text: str) -> ExportedController:
        doc = json.loads(text)
        if doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format')!r}; expected {FORMAT!r}")
        if doc.get("law") not in ("feedforward", "paper", "feedforward_current"):
            raise ValueError(f"unknown law {doc.get('law')!r}")
        return cls(doc)

    def _a(self, section, key):
        return np.asarray(self.doc[section][key], float)

    # ---- path ------------------------------------------------------------------------
    def path(self, s):
        """``(x, y, psi_c, kappa)`` at arc length ``s`` [m]."""
        p = self.doc["path"]
        L = float(p["length"])
        s = np.asarray(s, float)
        sw = np.mod(s, L) if p["closed"] else np.clip(s, 0.0, L)
        s0 = self._a("path", "s0")
        i = np.clip(np.searchsorted(s0, sw, side="right") - 1, 0, len(s0) - 1)
        sig = sw - s0[i]
        k, h0 = self._a("path", "kappa")[i], self._a("path", "h0")[i]
        half = 0.5 * k * sig
        sc = np.where(half == 0.0, 1.0, np.sin(half) / np.where(half == 0.0, 1.0, half))
        x = self._a("path", "x0")[i] + sig * sc * np.cos(h0 + half)
        y = self._a("path", "y0")[i] + sig * sc * np.sin(h0 + half)
        return x, y, h0 + k * sig, k

    def heading_lift(self, s):
        """The continuous tangent heading along the unwrapped arc length [rad]: ``psi_c``
        on an open path, ``psi_c(s - n length) + n Theta`` (``n = floor(s / length)``,
        ``Theta`` the heading gained over one pass) on a closed one."""
        p = self.doc["path"]
        L = float(p["length"])
        s = np.asarray(s, float)
        s0, h0, k = (self._a("path", key) for key in ("s0", "h0", "kappa"))
        if p["closed"]:
            n = np.floor(s / L)
            sl = s - n * L
        else:
            n, sl = 0.0 * s, np.clip(s, 0.0, L)
        i = np.clip(np.searchsorted(s0, sl, side="right") - 1, 0, len(s0) - 1)
        theta = h0[-1] + k[-1] * float(p["seg_len"][-1]) - h0[0]
        return h0[i] + k[i] * (sl - s0[i]) + n * theta

    # ---- the law -----------------------------------------------------------------------
    def signals(self, eta, nu, xc) -> dict:
        """Every signal of the law: ``tau``, ``xc_dot``, ``s_dot`` (before the stop at the
        ends), ``phi``, ``phi_dot``, ``z``, ``L``, ``K``, ``s1``, ``y1``, ``psi_f``,
        ``delta``, ``code``."""
        g = self.doc["guidance"]
        K1, K2, th, eps, gam = (float(g[k]) for k in ("K1", "K2", "theta_a", "eps", "gamma"))
        ud, vd, sgn, beta, Vd = (float(g[k]) for k in ("u_d", "v_d", "approach_sign",
                                                        "beta", "V_d"))
        eta, nu, xc = (np.asarray(a, float) for a in (eta, nu, xc))
        s = xc[..., 0]
        px, py, psi_c, kap = self.path(s)
        dx, dy = eta[..., 0] - px, eta[..., 1] - py
        s1 = np.cos(psi_c) * dx + np.sin(psi_c) * dy
        y1 = -np.sin(psi_c) * dx + np.cos(psi_c) * dy
        pf = eta[..., 2] - self.heading_lift(s) - 2.0 * np.pi * xc[..., 1]
        cf, sf = np.cos(pf), np.sin(pf)
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        current = self.doc["law"] == "feedforward_current"
        if current:
            sd, r_d, dr_d, e, gy, delta, obs = self._crab(eta, nu, xc, s1, y1, pf, psi_c,
                                                          kap)
        else:
            # target and error kinematics along the measured nu; kappa' = 0 on every segment
            sd = K1 * s1 + ud * cf - vd * sf
            ds1 = -sd * (1 - kap * y1) + u * cf - v * sf
            dy1 = -kap * sd * s1 + u * sf + v * cf
            dpf = r - kap * sd
            dsd = K1 * ds1 - (ud * sf + vd * cf) * dpf
            # delta(y1) and g = delta'(y1), with rates
            d = np.abs(y1) + eps
            dd = np.sign(y1) * dy1
            a = th * y1 / d
            da = th * (dy1 * d - y1 * dd) / d**2
            sq = np.sqrt(1 - a * a)
            delta = -beta + sgn * np.arcsin(a)
            ddelta = sgn * da / sq
            gd = sgn * th * eps / (d * d * sq)
            dgd = -gd * (2 * dd / d - a * da / (sq * sq))
            e = pf - delta
            de = dpf - ddelta
            # r_d and its total derivative
            ydd = -kap * sd * s1 + ud * sf + vd * cf
            dydd = -kap * (dsd * s1 + sd * ds1) + (ud * cf - vd * sf) * dpf
            w = 0.5 * (pf + delta) + beta
            sn, dsn = _sinc(0.5 * e)
            sigma = np.cos(w) * sn
            dsigma = -np.sin(w) * 0.5 * (dpf + ddelta) * sn + np.cos(w) * dsn * 0.5 * de
            r_d = kap * sd + gd * ydd - K2 * e - gam * Vd * y1 * sigma
            dr_d = kap * dsd + dgd * ydd + gd * dydd - K2 * de - gam * Vd * (dy1 * sigma
                                                                             + y1 * dsigma)
            gy = y1 - e * gd / gam
        zero = 0.0 * s1
        phi = np.stack([zero + ud, zero + vd, r_d], axis=-1)
        phi_dot = np.stack([zero, zero, dr_d], axis=-1)
        z = nu - phi
        L = np.stack([s1 * cf + gy * sf, -s1 * sf + gy * cf, e / gam], axis=-1)
        # gain scheduling: linear in the clipped surge speed between the design ends
        sch = self.doc["scheduling"]
        pmin, pmax = float(sch["p_min"]), float(sch["p_max"])
        p = np.clip(u, pmin, pmax)
        lam = ((p - pmin) / (pmax - pmin))[..., None, None]
        W = (1 - lam) * self._a("gains", "W_min") + lam * self._a("gains", "W_max")
        K = W @ self._a("gains", "P")
        Pinv, Kz = self._a("gains", "P_inv"), self._a("gains", "Kz")
        corr = (np.einsum("ij,jk,...k->...i", Pinv, Kz, z)
                + np.einsum("ij,...j->...i", Pinv, L)) / (2 * float(self.doc["gains"]["mu"]))
        Binv = self._a("model", "B_inv")
        if self.doc["law"] != "paper":
            Dp = self._a("model", "D0") + p[..., None, None] * self._a("model", "D1")
            A = -self._a("model", "M_inv") @ Dp
            ff = phi_dot - np.einsum("...ij,...j->...i", A, phi) - corr
            uu = np.einsum("...ij,...j->...i", K, z) + ff @ Binv.T
        else:
            uu = np.einsum("...ij,...j->...i", K, nu) + (phi_dot - corr) @ Binv.T
        tau = uu @ self._a("model", "B_u").T
        if current:  # the force-bias observer (sec. 9.11): tau_cmd = B_u u - S_b(f_hat)
            tau, bias_rates = self._bias(nu, xc, tau)
            obs = np.concatenate([obs, bias_rates], axis=-1)
        # the target stops at the ends of an open path
        Lp = float(self.doc["path"]["length"])
        stop = (~np.asarray(self.doc["path"]["closed"])
                & (((s >= Lp) & (sd > 0)) | ((s <= 0) & (sd < 0))))
        sdot = np.where(stop, 0.0, sd)
        xc_dot = np.stack([sdot, 0.0 * sdot], axis=-1)  # k0 is a constant
        if current:
            xc_dot = np.concatenate([xc_dot, obs], axis=-1)
        lim = self.doc["limits"]
        code = (np.where((u < pmin) | (u > pmax), SPEED_RANGE, OK)
                | np.where((np.abs(y1) > lim["R_y"]) | (np.abs(s1) > lim["R_s"]),
                           OUTSIDE_REGION, OK))
        bad = ~(np.all(np.isfinite(eta), -1) & np.all(np.isfinite(nu), -1)
                & np.all(np.isfinite(xc), -1) & np.all(np.isfinite(tau), -1)
                & np.all(np.isfinite(xc_dot), -1))
        tau = np.where(bad[..., None], 0.0, tau)
        xc_dot = np.where(bad[..., None], 0.0, xc_dot)
        code = np.where(bad, NONFINITE, code)
        return dict(tau=tau, xc_dot=xc_dot, s_dot=sd, phi=phi, phi_dot=phi_dot, z=z, L=L,
                    K=K, s1=s1, y1=y1, psi_f=pf, delta=delta, code=code)

    def _crab(self, eta, nu, xc, s1, y1, pf, psi_c, kap):
        """The current law's kinematic part (docs/theory.md sec. 9, the JSON's rule
        ``current_law``): ``(s_dot, r_d, r_d_dot, e, g_y, delta, observer rates (..., 4))``.
        """
        g, c = self.doc["guidance"], self.doc["current"]
        K1, K2, th, eps, gam = (float(g[k]) for k in ("K1", "K2", "theta_a", "eps", "gamma"))
        ud, vd, beta, Vd = (float(g[k]) for k in ("u_d", "v_d", "beta", "V_d"))
        r0, r1, k1, k2 = (float(c[k]) for k in ("r0", "r1", "k1", "k2"))
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        qt = eta[..., :2] - xc[..., 2:4]
        ps = eta[..., 2]
        vel = np.stack([np.cos(ps) * u - np.sin(ps) * v, np.sin(ps) * u + np.cos(ps) * v], -1)
        qh_dot, vh_dot = vel + xc[..., 4:6] + k1 * qt, k2 * qt
        # saturated estimate and its rate: Vu = f(|V|) V, f = sigma(|V|)/|V|
        Vx, Vy = _D(xc[..., 4], vh_dot[..., 0]), _D(xc[..., 5], vh_dot[..., 1])
        rr = _dsqrt(Vx * Vx + Vy * Vy)
        out = rr.v > r0
        w = r1 - r0
        t = np.tanh(np.where(out, rr.v - r0, 0.0) / w)
        fv = np.where(out, (r0 + w * t) / np.where(out, rr.v, 1.0), 1.0)
        # d/dt [(r0 + w tanh((r - r0)/w)) / r] = ((1 - t^2) r - (r0 + w t)) r' / r^2
        fd = np.where(out, ((1 - t * t) * rr.v - (r0 + w * t)) * np.where(out, rr.d, 0.0)
                      / np.where(out, rr.v, 1.0) ** 2, 0.0)
        f = _D(fv, fd)
        Ux, Uy = f * Vx, f * Vy

        def law(S1, Y1, PF, PC, ux, uy):
            cc, sc, cf, sf = _dcos(PC), _dsin(PC), _dcos(PF), _dsin(PF)
            cs, cy = cc * ux + sc * uy, cc * uy - sc * ux
            rho = cy / Vd
            sd = K1 * S1 + ud * cf - vd * sf + cs
            d = _D(np.abs(Y1.v), np.sign(Y1.v) * Y1.d) + eps
            sg = th * Y1 / d
            den = 1.0 + rho * sg
            a = (rho + sg) / den
            root = _dsqrt(1.0 - a * a)
            delta = -beta - _D(np.arcsin(a.v), a.d / np.sqrt(1.0 - a.v * a.v))
            d_y = -(1.0 - rho * rho) * (th * eps) / (den * den * d * d * root)
            d_rho = -(1.0 - sg * sg) / (den * den * root)
            e = PF - delta
            ydd = -(kap * sd * S1) + ud * sf + vd * cf + cy
            ddot = d_y * ydd - d_rho * kap * sd * cs / Vd
            sn, dsn = _sinc(0.5 * e.v)
            sigma = _dcos(0.5 * (PF + delta) + beta) * _D(sn, dsn * 0.5 * e.d)
            r_d = kap * sd + ddot - K2 * e - gam * Vd * Y1 * sigma
            return r_d, sd, e, Y1 - e * d_y / gam, cs, cy, delta

        z0 = 0.0 * s1
        b = law(_D(s1), _D(y1), _D(pf), _D(psi_c), _D(Ux.v), _D(Uy.v))
        sd, cs, cy = b[1].v, b[4].v, b[5].v
        ds1 = -sd * (1 - kap * y1) + u * np.cos(pf) - v * np.sin(pf) + cs
        dy1 = -kap * sd * s1 + u * np.sin(pf) + v * np.cos(pf) + cy
        rd = law(_D(s1, ds1), _D(y1, dy1), _D(pf, r - kap * sd), _D(psi_c, kap * sd + z0),
                 Ux, Uy)[0]
        return (sd, b[0].v, rd.d, b[2].v, b[3].v, b[6].v,
                np.concatenate([qh_dot, vh_dot], axis=-1))

    def _bias(self, nu, xc, tau):
        """``(tau_cmd, [nu_hat_dot, b_hat_dot])`` of the force-bias observer (the JSON's
        rule ``current_law``); ``bias_enabled = 0``: ``tau`` unchanged, rates 0."""
        c = self.doc["current"]
        if float(c["bias_enabled"]) == 0.0:
            return tau, np.zeros(np.shape(nu)[:-1] + (6,))
        l1, l2 = float(c["l1"]), float(c["l2"])
        f0 = np.array([float(c[k]) for k in ("f0_X", "f0_Y", "f0_N")])
        bh = xc[..., 9:12]
        fh = bh @ self._a("model", "M").T
        a, w = np.abs(fh), 0.2 * f0
        tau = tau - np.sign(fh) * np.where(a > f0, f0 + w * np.tanh((a - f0) / w), a)
        ev = nu - xc[..., 6:9]
        return tau, np.concatenate([self._accel(nu, tau) + bh + l1 * ev, l2 * ev], axis=-1)

    def _accel(self, nu, tau):
        """``M^-1 (tau - (D0 + u D1) nu)`` of the law's model [m/s^2, m/s^2, rad/s^2]."""
        Du = self._a("model", "D0") + nu[..., 0, None, None] * self._a("model", "D1")
        return (tau - np.einsum("...ij,...j->...i", Du, nu)) @ self._a("model", "M_inv").T

    def _bias_step(self, dt, nu, xc, tau):
        """``(nu_hat, b_hat)`` after ``dt`` [s] with ``nu`` and ``tau`` held: per body axis
        by the augmented matrix exponential."""
        c = self.doc["current"]
        l1, l2 = float(c["l1"]), float(c["l2"])
        nu2, xc2 = np.atleast_2d(nu), np.atleast_2d(xc)
        acc = np.atleast_2d(self._accel(nu2, np.atleast_2d(tau)))
        out = np.empty((xc2.shape[0], 6))
        for j in range(xc2.shape[0]):
            for i in range(3):
                A = np.array([[-l1, 1.0, acc[j, i] + l1 * nu2[j, i]],
                              [-l2, 0.0, l2 * nu2[j, i]], [0.0, 0.0, 0.0]]) * dt
                x = _expm(A) @ np.array([xc2[j, 6 + i], xc2[j, 9 + i], 1.0])
                out[j, i], out[j, 3 + i] = x[0], x[1]
        return out.reshape(np.shape(xc)[:-1] + (6,))

    def law(self, eta, nu, xc):
        """``(tau, xc_dot, code)``, as ``pfctl_law``."""
        with np.errstate(all="ignore"):
            sig = self.signals(eta, nu, xc)
        return sig["tau"], sig["xc_dot"], sig["code"]

    def step(self, dt: float, eta, nu, xc):
        """``(xc_next, tau, code)``, as ``pfctl_step``: tau held over ``dt`` [s], ``xc``
        advanced by explicit Euler, ``s`` stopped at the ends of an open path."""
        xc = np.asarray(xc, float)
        if not np.isfinite(dt) or dt < 0:
            return xc.copy(), np.zeros(np.shape(nu)), np.full(np.shape(xc)[:-1], BAD_STEP)
        tau, xc_dot, code = self.law(eta, nu, xc)
        nxt = xc + dt * xc_dot
        if self.doc["law"] == "feedforward_current":
            nxt[..., 2:6] = self._observer_step(dt, np.asarray(eta, float),
                                                np.asarray(nu, float), xc)
            if float(self.doc["current"]["bias_enabled"]) != 0.0:
                nxt[..., 6:12] = self._bias_step(dt, np.asarray(nu, float), xc, tau)
        p = self.doc["path"]
        if not p["closed"]:
            s = nxt[..., 0]
            s = np.where((xc_dot[..., 0] > 0) & (s > p["length"]), p["length"], s)
            s = np.where((xc_dot[..., 0] < 0) & (s < 0), 0.0, s)
            nxt[..., 0] = s
        bad = (code & NONFINITE) != 0
        nxt = np.where(bad[..., None], xc, nxt)
        return nxt, tau, code

    def _observer_step(self, dt, eta, nu, xc):
        """``(q_hat, V_hat)`` after ``dt`` [s] of ``x' = A x + b`` per NED axis with ``q``
        and ``R(psi) [u, v]`` held: the augmented system ``[x; 1]' = [[A, b], [0, 0]]``
        by its matrix exponential."""
        c = self.doc["current"]
        k1, k2 = float(c["k1"]), float(c["k2"])
        ps = eta[..., 2]
        vel = np.stack([np.cos(ps) * nu[..., 0] - np.sin(ps) * nu[..., 1],
                        np.sin(ps) * nu[..., 0] + np.cos(ps) * nu[..., 1]], -1)
        xc2 = np.atleast_2d(xc)
        eta2, vel2 = np.atleast_2d(eta), np.atleast_2d(vel)
        out = np.empty((xc2.shape[0], 4))
        for j in range(xc2.shape[0]):
            for i in range(2):
                q = eta2[j, i]
                M = np.array([[-k1, 1.0, vel2[j, i] + k1 * q], [-k2, 0.0, k2 * q],
                              [0.0, 0.0, 0.0]]) * dt
                x = _expm(M) @ np.array([xc2[j, 2 + i], xc2[j, 4 + i], 1.0])
                out[j, i], out[j, 2 + i] = x[0], x[1]
        return out.reshape(np.shape(xc)[:-1] + (4,))

    def init(self, eta, nu) -> np.ndarray:
        """``xc`` at the start, as ``pfctl_init(eta, nu, xc)``.

        Parameters
        ----------
        eta : array_like, (3,)
            First measured ``[x, y, psi]`` [m, m, rad] (NED, continuous heading).
        nu : array_like, (3,)
            First measured ``[u, v, r]`` through the water [m/s, m/s, rad/s].

        Returns
        -------
        numpy.ndarray, (n_states,)
            ``s`` at the closest path point, the heading branch
            ``k0 = floor((psi0 - psi_c_lift(s) + pi) / (2 pi))``; for
            ``feedforward_current`` also ``q_hat = eta[:2]``, ``V_hat = 0``,
            ``nu_hat = nu`` (0 if ``nu`` is not finite) and ``b_hat = 0``. Other laws do
            not use ``nu``. A non-finite position gives zeros.
        """
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        xc = np.zeros(len(self.doc["states"]))
        if not np.all(np.isfinite(eta[:2])):
            return xc
        c = self.doc["init"]
        L = float(self.doc["path"]["length"])
        n = int(min(max(L / c["resolution"], c["min_points"]), c["max_points"]))
        s = np.linspace(0.0, L, n + 1)
        x, y, _, _ = self.path(s)
        j = int(np.argmin((x - eta[0]) ** 2 + (y - eta[1]) ** 2))
        lo, hi = s[max(j - 1, 0)], s[min(j + 1, n)]
        gr = c["golden_ratio"]

        def d2(si):
            xi, yi, _, _ = self.path(si)
            return (xi - eta[0]) ** 2 + (yi - eta[1]) ** 2

        for _ in range(int(c["golden_iterations"])):
            a, b = hi - gr * (hi - lo), lo + gr * (hi - lo)
            if d2(a) < d2(b):
                hi = b
            else:
                lo = a
        xc[0] = 0.5 * (lo + hi)
        if np.isfinite(eta[2]):
            xc[1] = np.floor((eta[2] - self.heading_lift(xc[0]) + np.pi) / (2.0 * np.pi))
        if self.doc["law"] == "feedforward_current":
            xc[2:4] = eta[:2]
            if np.all(np.isfinite(nu)):
                xc[6:9] = nu  # the bias observer starts without error
        return xc
