"""The closed loop's right-hand side for one state in scalar Python: the fast kernel.

Why: the reference :meth:`pfctl.closedloop.ClosedLoop.rhs` is written vectorized over
leading axes (one state or a batch of scenarios, and the recording), so for the one state
an integrator asks about it spends a few hundred us in the overhead of a hundred small
numpy operations, dual numbers and dicts. This module computes the same ``dX/dt`` with
plain floats and the ``math`` module: every matrix is flattened once into floats captured
by a closure, the path segment is looked up once per call, and the exact ``phi_dot`` of
:meth:`pfctl.guidance.KinematicLaw.phi_and_rate` is carried by hand as (value, derivative)
pairs in the order the dual numbers of :mod:`pfctl.ad` take. One evaluation costs ~15 us,
and agrees with the reference to round-off (``tests/test_kernel.py``: within 1e-12
relative on random states of every Kaminer config and variants, saturated allocation and
path ends included).

The contract (:func:`covers`, :func:`uncovered`): the Kaminer controller with the laws
:data:`KERNEL_LAWS`, the plants :data:`KERNEL_PLANTS` (nominal model; truth plant with
Coriolis and current), thrusters with and without (shaft-speed) time constants behind the
pseudo-inverse allocation (and, when a thrust limit binds, the allocator's exact BVLS
solution, :meth:`pfctl.allocation.Allocator.allocate`, called as is), and ``tau`` clipped or
unlimited without an allocator. Anything else (the ILOS + PID baseline, a law this module
does not know, thrust states without an allocator) makes :func:`make_rhs` raise
:class:`KernelNotCovered`; :func:`pfctl.simulate.integrate` then integrates the reference
and says so in its statistics. Never a silent fallback to another law.

Built in stages that mirror the reference's (each tested against its counterpart):
:func:`make_path_errors` (:func:`pfctl.guidance.path_errors`), :func:`make_guidance`
(``phi``, ``phi_dot``, ``s_dot``, ``delta``), :func:`make_law` (``tau_cmd`` of
:meth:`pfctl.control.Controller.command`), :func:`make_actuators`
(:meth:`pfctl.closedloop.ClosedLoop.actuate`) and :func:`make_plant`
(:meth:`pfctl.closedloop.ClosedLoop.plant`, Coriolis of :func:`pfctl.gnc.coriolis`
inlined). A state the kernel cannot evaluate in floats (a non-finite entry or result, a
math domain error or an overflow of a diverging run) is evaluated by the reference, so the
integrator sees exactly the reference's inf/NaN and its retreat and event logic are
unchanged.

Assumption shared with the reference: curvature is piecewise constant along every
:class:`pfctl.paths.Path` (``dcurvature == 0``, docs/theory.md), so ``kappa`` carries no
derivative. Pure functions over frozen data: the closures hold floats and tuples only.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable
from math import asin, cos, floor, isfinite, pi, sin, sqrt

import numpy as np

from .closedloop import ClosedLoop
from .paths import Path

TWO_PI = 2.0 * pi
_SINC_EPS = float(np.finfo(float).eps)
"""``np.sinc`` evaluates ``sin(y)/y`` at ``y = eps`` where ``y == 0``."""

KERNEL_LAWS = ("feedforward", "paper")
"""The control laws the kernel implements (:mod:`pfctl.control`); its own list, so that a
law added to ``control.LAWS`` is refused here until the kernel has its stage."""
KERNEL_PLANTS = ("nominal", "truth")
"""The plants the kernel implements: the controller's model, the 3-DOF truth plant."""


class KernelNotCovered(ValueError):
    """The scalar kernel does not implement this closed loop (integrate the reference)."""


def uncovered(loop: ClosedLoop) -> str | None:
    """Why the kernel does not cover ``loop``, or None when it does."""
    if loop.baseline is not None:
        return "the ILOS + PID baseline controller is not in the kernel"
    if loop.controller.law not in KERNEL_LAWS:  # e.g. feedforward_current (observer states)
        return (f"law {loop.controller.law!r} is not in the kernel; it implements "
                f"{', '.join(KERNEL_LAWS)}")
    if loop.current_turn != 0:
        return "a turning current (plant state theta_c) is not in the kernel"
    if loop.allocator is None and loop.has_thrust_states:
        return "thruster time constants without an allocator are not in the kernel"
    if loop.rows.n != 1:
        return f"the kernel evaluates one plant, not {loop.rows.n} rows"
    return None


def covers(loop: ClosedLoop) -> bool:
    """True when :func:`make_rhs` builds the scalar kernel for ``loop``."""
    return uncovered(loop) is None


def make_path_errors(path: Path, k0: float | None = None) -> Callable:
    """``errors(x, y, psi, s) -> (s1, y1, psi_f, psi_c, kappa)`` for one state, in floats.

    The scalar form of :func:`pfctl.guidance.path_errors` with :class:`pfctl.paths.Path`'s
    evaluators: ``s`` wrapped (closed path) or clamped (open), one segment lookup, the
    point ``p(s)`` with the ``k -> 0``-exact sinc form, and the continuous heading error
    ``psi_f = psi - psi_c^lift(s) - 2 pi k0`` (:meth:`pfctl.paths.Path.heading_lift`: on a
    closed path ``n = floor(s / length)`` turns of ``Theta`` on the unwrapped ``s``);
    ``k0 = None`` the wrapped ``ssa(psi - psi_c)`` (as the reference).
    """
    s0 = tuple(float(v) for v in path.s0)
    x0 = tuple(float(v) for v in path.x0)
    y0 = tuple(float(v) for v in path.y0)
    h0 = tuple(float(v) for v in path.h0)
    kk = tuple(float(v) for v in path.k)
    n = len(s0)
    length = path.length
    closed = bool(path.closed)
    eps = _SINC_EPS
    theta = float(path.total_turning)
    wrapped = k0 is None
    offset = 0.0 if k0 is None else TWO_PI * float(k0)

    def errors(x, y, psi, s):
        lift = 0.0  # n Theta of the lift, on a closed path
        if closed:
            nt = floor(s / length)
            sl = s - nt * length  # the lift's own wrap (as Path.heading_lift)
            lift = nt * theta
            s = s % length
        elif s < 0.0:
            s = 0.0
        elif s > length:
            s = length
        if n == 1:
            i = 0
        else:
            i = bisect_right(s0, s) - 1
            i = 0 if i < 0 else (n - 1 if i >= n else i)
        sig = s - s0[i]
        h, k = h0[i], kk[i]
        half = 0.5 * k * sig
        ys = pi * (half / pi)  # as np.sinc(half / pi)
        if ys == 0.0:
            ys = eps
        ssig = sig * (sin(ys) / ys)
        mid = h + half
        dx = x - (x0[i] + ssig * cos(mid))
        dy = y - (y0[i] + ssig * sin(mid))
        psi_c = h + k * sig
        c, sn = cos(psi_c), sin(psi_c)
        if wrapped:  # a state outside a run: ssa(psi - psi_c)
            return (c * dx + sn * dy, -sn * dx + c * dy, (psi - psi_c + pi) % TWO_PI - pi,
                    psi_c, k)
        if closed:
            j = 0 if n == 1 else bisect_right(s0, sl) - 1
            j = 0 if j < 0 else (n - 1 if j >= n else j)
            psi_l = h0[j] + kk[j] * (sl - s0[j]) + lift
        else:
            psi_l = psi_c
        # (a + pi) - pi rounds as the wrapped form did (guidance.path_errors)
        return (c * dx + sn * dy, -sn * dx + c * dy, ((psi - psi_l - offset) + pi) - pi,
                psi_c, k)

    return errors


def _flat(A) -> tuple:
    """Row-major floats of a matrix."""
    return tuple(float(v) for v in np.asarray(A, float).ravel())


def make_guidance(kin) -> Callable:
    """``guidance(s1, y1, psi_f, kappa, u, v, r) -> (sd, r_d, r_dd, de, e, g, cpf, spf)``.

    The scalar form of :meth:`pfctl.guidance.KinematicLaw.phi_and_rate` (``phi =
    (u_d, v_d, r_d)``, ``phi_dot = (0, 0, r_dd)``, ``s_dot = sd``, ``delta = de``) along the
    measured motion, with what the law needs besides: ``e = psi_f - delta``, ``g = d delta /
    d y1`` and ``cos, sin psi_f``.
    """
    K1, K2, theta_a, eps, gamma = (float(kin.K1), float(kin.K2), float(kin.theta_a),
                                   float(kin.eps), float(kin.gamma))
    u_d, v_d, sign = float(kin.u_d), float(kin.v_d), float(kin.sign)
    beta, V_d = kin.beta, kin.V_d
    dd_num = sign * theta_a * eps  # numerator of d delta / d y1

    def guidance(s1, y1, psi_f, kappa, u, v, r):
        cpf, spf = cos(psi_f), sin(psi_f)
        sd = K1 * s1 + u_d * cpf - v_d * spf  # target speed
        ds1 = -sd * (1 - kappa * y1) + u * cpf - v * spf  # kinematics (tangent)
        dy1 = -kappa * sd * s1 + u * spf + v * cpf
        dpf = r - kappa * sd
        # target speed along the tangent (r_d's sd; kappa has no derivative)
        sdd = ds1 * K1 + (-spf * dpf) * u_d - (cpf * dpf) * v_d
        # delta(y1) = -beta + sign asin(theta_a y1 / (|y1| + eps))
        if y1 > 0.0:
            ay, day = y1, dy1
        elif y1 < 0.0:
            ay, day = -y1, -dy1
        else:
            ay, day = 0.0, 0.0 * dy1
        d = ay + eps
        num, dnum = y1 * theta_a, dy1 * theta_a
        a = num / d
        da = (dnum * d - num * day) / d**2
        de = asin(a) * sign - beta
        w = 1.0 - a * a
        dde = da / sqrt(w) * sign  # (da / sqrt(1 - a^2)) sign
        e, ed = psi_f - de, dpf - dde
        # ydot_d = -kappa sd s1 + u_d sin psi_f + v_d cos psi_f
        P_, Pd = -kappa * sd, -kappa * sdd
        yd = P_ * s1 + spf * u_d + cpf * v_d
        ydd = (Pd * s1 + P_ * ds1) + (cpf * dpf) * u_d + (-spf * dpf) * v_d
        # d delta / d y1 = sign theta_a eps / (d^2 sqrt(1 - a^2)), and its derivative
        d2, d2d = d * d, day * d + d * day
        dw = -(da * a + a * da)
        sq = sqrt(w)
        sqd = 0.5 * dw / sq
        Q, Qd = d2 * sq, d2d * sq + d2 * sqd
        g = dd_num / Q
        gd = -dd_num * Qd / Q**2
        ddv, ddd = g * yd, gd * yd + g * ydd  # delta_dot
        # sigma = cos((psi_f + delta)/2 + beta) sinc(e/2)
        arg = 0.5 * (psi_f + de) + beta
        argd = 0.5 * (dpf + dde)
        ca, cad = cos(arg), -sin(arg) * argd
        hv, hd = e * 0.5, ed * 0.5
        if abs(hv) < 1e-4:
            fv, df = 1.0 - hv * hv / 6.0, -hv / 3.0 + hv**3 / 30.0
        else:
            sh = sin(hv)
            fv, df = sh / hv, (hv * cos(hv) - sh) / hv**2
        fd = df * hd
        sg, sgd = ca * fv, cad * fv + ca * fd
        # r_d = kappa sd + delta_dot - K2 e - gamma y1 V_d sigma
        G, Gd = y1 * gamma * V_d, dy1 * gamma * V_d
        r_d = kappa * sd + ddv - e * K2 - G * sg
        r_dd = (0.0 * sd + kappa * sdd) + ddd - ed * K2 - (Gd * sg + G * sgd)
        return sd, r_d, r_dd, de, e, g, cpf, spf

    return guidance


def make_law(ctrl) -> Callable:
    """``law(s1, y1, u, v, r, r_d, r_dd, e, g, cpf, spf) -> (tau_cmd_0, _1, _2)``.

    The scalar form of the law in :meth:`pfctl.control.Controller.command` (``feedforward``
    or ``paper``, :data:`KERNEL_LAWS`) from the guidance stage's outputs. Raises
    :class:`KernelNotCovered` for any other law.
    """
    if ctrl.law not in KERNEL_LAWS:
        raise KernelNotCovered(f"law {ctrl.law!r} is not in the kernel; it implements "
                               f"{', '.join(KERNEL_LAWS)}")
    kin, ves = ctrl.kin, ctrl.vessel
    u_d, v_d, gamma = float(kin.u_d), float(kin.v_d), float(kin.gamma)
    feedforward = ctrl.law == "feedforward"
    p_min, p_max = float(ctrl.p_min), float(ctrl.p_max)
    p_span = p_max - p_min
    two_mu = 2.0 * float(ctrl.mu)
    # K(p) = W(p) P = (1 - lam) W_1 P + lam W_2 P
    Ka = _flat(ctrl.W_ends[0] @ ctrl.P)
    Kb = _flat(ctrl.W_ends[1] @ ctrl.P)
    (pk00, pk01, pk02, pk10, pk11, pk12, pk20, pk21, pk22) = _flat(ctrl.PinvKz)
    (pi00, pi01, pi02, pi10, pi11, pi12, pi20, pi21, pi22) = _flat(ctrl.Pinv)
    (bi00, bi01, bi02, bi10, bi11, bi12, bi20, bi21, bi22) = _flat(ctrl.Binv)
    (bu00, bu01, bu02, bu10, bu11, bu12, bu20, bu21, bu22) = _flat(ves.B_u)
    # A(p) = -M^-1 D(p) = A0 + p A1 at the nominal q (pfctl.vessel.Vessel.A)
    Dq_nom = ves.D0 + sum((q * Dk for q, Dk in zip(ves.q_nominal, ves.Dq)),
                          np.zeros((3, 3)))
    (a000, a001, a002, a010, a011, a012, a020, a021, a022) = _flat(-ves.Minv @ Dq_nom)
    (a100, a101, a102, a110, a111, a112, a120, a121, a122) = _flat(-ves.Minv @ ves.D1)

    def law(s1, y1, u, v, r, r_d, r_dd, e, g, cpf, spf):
        z0, z1, z2 = u - u_d, v - v_d, r - r_d
        # coupling L = dV/dx g2
        gy = y1 - e * g / gamma
        L0, L1, L2 = s1 * cpf + gy * spf, -s1 * spf + gy * cpf, e / gamma + 0.0 * s1
        # corr = (P^-1 Kz z + P^-1 L^T) / (2 mu)
        c0 = ((pk00 * z0 + pk01 * z1 + pk02 * z2)
              + (pi00 * L0 + pi01 * L1 + pi02 * L2)) / two_mu
        c1 = ((pk10 * z0 + pk11 * z1 + pk12 * z2)
              + (pi10 * L0 + pi11 * L1 + pi12 * L2)) / two_mu
        c2 = ((pk20 * z0 + pk21 * z1 + pk22 * z2)
              + (pi20 * L0 + pi21 * L1 + pi22 * L2)) / two_mu
        p = p_min if u < p_min else (p_max if u > p_max else u)
        lam = (p - p_min) / p_span
        ml = 1.0 - lam
        k00, k01, k02, k10, k11, k12, k20, k21, k22 = (
            ml * Ka[0] + lam * Kb[0], ml * Ka[1] + lam * Kb[1], ml * Ka[2] + lam * Kb[2],
            ml * Ka[3] + lam * Kb[3], ml * Ka[4] + lam * Kb[4], ml * Ka[5] + lam * Kb[5],
            ml * Ka[6] + lam * Kb[6], ml * Ka[7] + lam * Kb[7], ml * Ka[8] + lam * Kb[8])
        if feedforward:
            # ff = phi_dot - A(p) phi - corr;  uc = K z + B^-1 ff
            f0 = -((a000 + p * a100) * u_d + (a001 + p * a101) * v_d
                   + (a002 + p * a102) * r_d) - c0
            f1 = -((a010 + p * a110) * u_d + (a011 + p * a111) * v_d
                   + (a012 + p * a112) * r_d) - c1
            f2 = r_dd - ((a020 + p * a120) * u_d + (a021 + p * a121) * v_d
                         + (a022 + p * a122) * r_d) - c2
            w0, w1, w2 = z0, z1, z2
        else:
            # paper: ff = phi_dot - corr;  uc = K nu + B^-1 ff
            f0, f1, f2 = -c0, -c1, r_dd - c2
            w0, w1, w2 = u, v, r
        uc0 = k00 * w0 + k01 * w1 + k02 * w2 + (bi00 * f0 + bi01 * f1 + bi02 * f2)
        uc1 = k10 * w0 + k11 * w1 + k12 * w2 + (bi10 * f0 + bi11 * f1 + bi12 * f2)
        uc2 = k20 * w0 + k21 * w1 + k22 * w2 + (bi20 * f0 + bi21 * f1 + bi22 * f2)
        return (bu00 * uc0 + bu01 * uc1 + bu02 * uc2,
                bu10 * uc0 + bu11 * uc1 + bu12 * uc2,
                bu20 * uc0 + bu21 * uc1 + bu22 * uc2)

    return law


def make_actuators(loop: ClosedLoop) -> Callable:
    """``actuate(tc0, tc1, tc2, xs) -> (f_cmd, ta0, ta1, ta2)``: the scalar form of
    :meth:`pfctl.closedloop.ClosedLoop.actuate` (``f_cmd`` a list, or None without an
    allocator; ``xs`` the state as a list, for the thrust states)."""
    alloc = loop.allocator
    if alloc is None and loop.has_thrust_states:
        raise KernelNotCovered("thruster time constants without an allocator are not in "
                               "the kernel")
    limit = bool(loop.limit)
    tmax0, tmax1, tmax2 = (float(v) for v in loop.vessel.tau_max)
    if alloc is None:
        def clip(tc0, tc1, tc2, xs):
            if limit:
                return (None, -tmax0 if tc0 < -tmax0 else (tmax0 if tc0 > tmax0 else tc0),
                        -tmax1 if tc1 < -tmax1 else (tmax1 if tc1 > tmax1 else tc1),
                        -tmax2 if tc2 < -tmax2 else (tmax2 if tc2 > tmax2 else tc2))
            return None, tc0, tc1, tc2

        return clip
    Tp = np.asarray(alloc.T_pinv, float)
    Tpinv = tuple((float(a), float(b), float(c)) for a, b, c in Tp)
    fmax = tuple(float(v) for v in alloc.thrusters.f_max)
    Tm = np.asarray(alloc.thrusters.T, float)
    T0, T1, T2 = (tuple(float(v) for v in row) for row in Tm)
    n_thr = len(fmax)
    Kthr = tuple(float(v) for v in alloc.thrusters.K)
    rows = tuple(zip(Tpinv, fmax))
    allocate = alloc.allocate
    n_f = loop.n_thrust_states
    f_stop = 7 + n_f

    def actuate(tc0, tc1, tc2, xs):
        f_cmd = [q0 * tc0 + q1 * tc1 + q2 * tc2 for (q0, q1, q2), _ in rows]
        for fi, (_, fm) in zip(f_cmd, rows):
            if not -fm <= fi <= fm:  # a limit binds: the exact BVLS solution
                f_cmd = allocate(np.array([tc0, tc1, tc2])).tolist()
                break
        # thrust K |n| n of the shaft-speed states, or the commanded thrust (ideal)
        f = ([kj * abs(nj) * nj for kj, nj in zip(Kthr, xs[7:f_stop])] if n_f
             else f_cmd)
        ta0 = ta1 = ta2 = 0.0
        for j in range(n_thr):
            fj = f[j]
            ta0 += T0[j] * fj
            ta1 += T1[j] * fj
            ta2 += T2[j] * fj
        return f_cmd, ta0, ta1, ta2

    return actuate


def make_plant(loop: ClosedLoop) -> Callable:
    """``plant(u, v, r, ta0, ta1, ta2) -> nu_dot`` (3 floats): the scalar form of
    :meth:`pfctl.closedloop.ClosedLoop.plant` for one plant row; ``M nu_dot = tau - C(nu) nu
    - D nu`` with :func:`pfctl.gnc.coriolis` inlined (truth plant), or ``M nu_dot = tau -
    D(u) nu`` (nominal)."""
    pr = loop.rows
    if pr.n != 1:
        raise KernelNotCovered(f"the kernel evaluates one plant, not {pr.n} rows")
    ves = loop.vessel
    truth = pr.M is not None
    if truth:
        (mi00, mi01, mi02, mi10, mi11, mi12, mi20, mi21, mi22) = _flat(pr.Minv[0])
        (d00, d01, d02, d10, d11, d12, d20, d21, d22) = _flat(pr.D[0])
        m11, m22, m23 = (float(pr.M[0][i, j]) for i, j in ((0, 0), (1, 1), (1, 2)))
        e00 = e01 = e02 = e10 = e11 = e12 = e20 = e21 = e22 = 0.0
    else:
        (mi00, mi01, mi02, mi10, mi11, mi12, mi20, mi21, mi22) = _flat(ves.Minv)
        # D(u) = D0 + Dq(q_nominal) + u D1 (pfctl.vessel.Vessel.D)
        Dq_nom = ves.D0 + sum((q * Dk for q, Dk in zip(ves.q_nominal, ves.Dq)),
                              np.zeros((3, 3)))
        (d00, d01, d02, d10, d11, d12, d20, d21, d22) = _flat(Dq_nom)
        (e00, e01, e02, e10, e11, e12, e20, e21, e22) = _flat(ves.D1)

    def plant(u, v, r, ta0, ta1, ta2):
        if truth:  # C(nu) nu = [-w r, m11 u r, w u - m11 u v], w = m22 v + m23 r
            wv = m22 * v + m23 * r
            r0 = ta0 - (-wv * r)
            r1 = ta1 - m11 * u * r
            r2 = ta2 - (wv * u - m11 * u * v)
        else:
            r0, r1, r2 = ta0, ta1, ta2
        r0 -= (d00 + u * e00) * u + (d01 + u * e01) * v + (d02 + u * e02) * r
        r1 -= (d10 + u * e10) * u + (d11 + u * e11) * v + (d12 + u * e12) * r
        r2 -= (d20 + u * e20) * u + (d21 + u * e21) * v + (d22 + u * e22) * r
        return (mi00 * r0 + mi01 * r1 + mi02 * r2, mi10 * r0 + mi11 * r1 + mi12 * r2,
                mi20 * r0 + mi21 * r1 + mi22 * r2)

    return plant


def make_rhs(loop: ClosedLoop) -> Callable[[float, np.ndarray], np.ndarray]:
    """``rhs(t, X) -> dX/dt`` of ``loop``, the scalar kernel assembled from its stages.

    Same state layout and values as :meth:`ClosedLoop.rhs` (to round-off); ``X`` is a 1-D
    float array, the result a new one. Raises :class:`KernelNotCovered` (with the reason)
    for a loop outside the kernel's contract (:func:`uncovered`).
    """
    why = uncovered(loop)
    if why is not None:
        raise KernelNotCovered(why)
    ref_rhs = loop.rhs
    k0 = loop.rows.k0  # None before ClosedLoop.started: the wrapped heading error
    errors = make_path_errors(loop.path, None if k0 is None else float(k0[0]))
    guidance = make_guidance(loop.controller.kin)
    law = make_law(loop.controller)
    actuate = make_actuators(loop)
    plant = make_plant(loop)
    path_open = not loop.path.closed
    length = loop.path.length
    cx, cy = (float(v) for v in loop.rows.current[0])
    n_f = loop.n_thrust_states
    if n_f:
        tc = tuple(float(v) for v in np.maximum(loop.time_constant, 1e-9))
        Kthr = tuple(float(v) for v in loop.allocator.thrusters.K)
        f_stop = 7 + n_f

    def rhs(t, X):
        xs = X.tolist()
        if not isfinite(sum(xs)):
            return ref_rhs(t, X)
        try:
            x, y, psi, u, v, r, s = xs[:7]
            s1, y1, psi_f, psi_c, kappa = errors(x, y, psi, s)
            sd, r_d, r_dd, _, e, g, cpf, spf = guidance(s1, y1, psi_f, kappa, u, v, r)
            tc0, tc1, tc2 = law(s1, y1, u, v, r, r_d, r_dd, e, g, cpf, spf)
            f_cmd, ta0, ta1, ta2 = actuate(tc0, tc1, tc2, xs)
            nd0, nd1, nd2 = plant(u, v, r, ta0, ta1, ta2)
            cp, sp = cos(psi), sin(psi)
            if path_open and ((s >= length and sd > 0) or (s <= 0 and sd < 0)):
                sd = 0.0  # the target stops at the ends of an open path
            out = [cp * u - sp * v + cx, sp * u + cp * v + cy, r, nd0, nd1, nd2, sd]
            if n_f:
                # shaft speeds: n_dot = (n_cmd - n)/T, n_cmd = sign(f_cmd) sqrt(|f_cmd|/K)
                out += [((sqrt(fc / kj) if fc >= 0.0 else -sqrt(-fc / kj)) - ns) / tj
                        for fc, ns, tj, kj in zip(f_cmd, xs[7:f_stop], tc, Kthr)]
        except (ArithmeticError, ValueError):  # math domain error, overflow of a power
            return ref_rhs(t, X)
        if not isfinite(sum(out)):  # a diverging state: exactly the reference's inf/NaN
            return ref_rhs(t, X)
        return np.array(out)

    return rhs
