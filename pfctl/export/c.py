"""C99 code of the exported controller: ``pfctl_controller.h`` and ``pfctl_controller.c``.

Dependency-free (only ``<math.h>``), no allocation, no global mutable state; the path
geometry, the gains and the model are compiled in as ``static const`` tables. Numbers are
written with Python's shortest round-trip repr, so the C doubles equal pfctl's bit for bit.
The law follows docs/theory.md sec. 3-4; ``phi_dot`` is the exact total derivative of
``r_d``, written out by the chain rule (docs/export.md). No I/O.
"""

from __future__ import annotations

from string import Template

from . import c_current
from .model import FORMAT

HEADER = Template(r"""/* pfctl_controller.h
$comment */
#ifndef PFCTL_CONTROLLER_H
#define PFCTL_CONTROLLER_H

#define PFCTL_FORMAT "$format"
#define PFCTL_VERSION "$version"
#define PFCTL_SPEC_SHA256 "$spec_sha"
#define PFCTL_CERTIFIED $certified  /* 1: pfctl verify passed; 0: exported uncertified */
#define PFCTL_LAW "$law"

#define PFCTL_NX $nx  /* number of controller states: s, then any estimator states */
#define PFCTL_XC_S 0  /* xc[PFCTL_XC_S]: arc length of the virtual target on the path [m] */
#define PFCTL_XC_K0 1 /* xc[PFCTL_XC_K0]: heading branch k0 (an integer, rate 0), set by
                       * pfctl_init: psi_f = eta[2] - psi_c_lift(s) - 2 pi k0, not wrapped */

$xc_defs

/* Return codes of pfctl_law and pfctl_step: 0, or an OR of the bits below.
 * PFCTL_SPEED_RANGE     the measured surge speed nu[0] is outside the design range
 *                       [PFCTL_P_MIN, PFCTL_P_MAX]; the gain uses nu[0] clipped to it.
 *                       tau and xc_dot are written.
 * PFCTL_OUTSIDE_REGION  |y1| > PFCTL_R_Y or |s1| > PFCTL_R_S: outside the region on which
 *                       the constants of condition C.1 are certified. tau and xc_dot are
 *                       written.
 * PFCTL_NONFINITE       an input (eta, nu, xc) or a result is NaN or infinite: tau and
 *                       xc_dot are set to 0 (and pfctl_step leaves xc unchanged). Returned
 *                       alone.
 * PFCTL_BAD_STEP        pfctl_step only: dt is negative or not finite; tau is set to 0 and
 *                       xc is unchanged. Returned alone. */
#define PFCTL_OK 0
#define PFCTL_SPEED_RANGE 1
#define PFCTL_OUTSIDE_REGION 2
#define PFCTL_NONFINITE 4
#define PFCTL_BAD_STEP 8

#define PFCTL_P_MIN $p_min  /* design range of the surge speed [m/s] */
#define PFCTL_P_MAX $p_max
#define PFCTL_R_Y $R_y  /* certified region of C.1: |y1| <= R_Y [m], |s1| <= R_S [m] */
#define PFCTL_R_S $R_s
#define PFCTL_PATH_LENGTH $length  /* [m] */
#define PFCTL_PATH_CLOSED $closed

#ifdef __cplusplus
extern "C" {
#endif

/* The control law at one instant (time-invariant: t is unused).
 * eta = [x, y, psi] NED position [m] and heading [rad]; psi must be the CONTINUOUS heading
 * (integrated, never wrapped: unwrap a compass reading at every sample, e.g.
 * psi += remainder(psi_meas - psi, 2 pi), valid while |r| dt < pi); the heading error is
 * its continuous lift, so that V1 is continuous. nu = [u, v, r] body velocity through the
 * water [m/s, m/s, rad/s]; xc the controller states (xc[0] = s [m], xc[1] = k0).
 * Writes tau = [X, Y, N] [N, N, N m], the commanded generalized force before allocation
 * and saturation, and xc_dot = [s_dot, 0] [m/s] (zero at the ends of an open path when
 * the target would leave it; k0 is a constant), followed by the estimator rates of the
 * law's other states. Returns a code above. */
int pfctl_law(double t, const double eta[3], const double nu[3],
              const double xc[PFCTL_NX], double tau[3], double xc_dot[PFCTL_NX]);

/* One sample of sampled use: tau = the law at (eta, nu, xc), to be held for dt [s]; then
 * s <- s + dt s_dot (explicit Euler: for s, whose rate is held over the sample, the
 * exact integral), s stopped at the ends of an open path; $step_doc
 * Returns the law's code. */
int pfctl_step(double dt, const double eta[3], const double nu[3],
               double xc[PFCTL_NX], double tau[3]);

/* Initial controller states as pfctl simulate sets them, from the first measurement
 * eta (as for pfctl_law) and nu = [u, v, r] [m/s, m/s, rad/s] (through the water): s at
 * the path point closest to (eta[0], eta[1]) (grid search and golden-section
 * refinement); the heading branch k0 = floor((eta[2] - psi_c_lift(s) + pi) / (2 pi)),
 * so that psi_f starts in [-pi, pi); $init_doc
 * A non-finite position gives xc = 0 (a non-finite heading k0 = 0). Call it once,
 * before the first sample. */
void pfctl_init(const double eta[3], const double nu[3], double xc[PFCTL_NX]);

#ifdef __cplusplus
}
#endif

#endif /* PFCTL_CONTROLLER_H */
""")

SOURCE = Template(r"""/* pfctl_controller.c
$comment */
#include <math.h>

#include "pfctl_controller.h"

/* ---- path: tangent-continuous chain of lines and arcs ------------------------------ */
#define NSEG $nseg
static const double SEG_S0[NSEG] = {$s0};
static const double SEG_X0[NSEG] = {$x0};
static const double SEG_Y0[NSEG] = {$y0};
static const double SEG_H0[NSEG] = {$h0};
static const double SEG_KAPPA[NSEG] = {$kappa};
static const double SEG_LEN_LAST = $seg_len_last;  /* [m] */

/* ---- guidance ---------------------------------------------------------------------- */
static const double K1 = $K1;            /* [1/s] */
static const double K2 = $K2;            /* [1/s] */
static const double THETA_A = $theta_a;  /* [-] */
static const double EPS = $eps;          /* [m] */
static const double GAMMA = $gamma;      /* [1/m^2] */
static const double U_D = $u_d;          /* [m/s] */
static const double V_D = $v_d;          /* [m/s] */
static const double APPROACH_SIGN = $approach_sign;  /* -1 corrected, +1 as printed */
static const double BETA = $beta;        /* atan2(v_d, u_d) [rad] */
static const double VD_NORM = $V_d;      /* |(u_d, v_d)| [m/s] */

/* ---- gains and model (3x3, rows first) ---------------------------------------------- */
static const double W_MIN[3][3] = $W_min;  /* W at p_min */
static const double W_MAX[3][3] = $W_max;  /* W at p_max */
static const double P[3][3] = $P;
static const double P_INV[3][3] = $P_inv;
static const double P_INV_KZ[3][3] = $P_inv_Kz;  /* P^-1 Kz */
static const double MU = $mu;                   /* [m^2] */
static const double M_INV[3][3] = $M_inv;
static const double D0[3][3] = $D0;  /* D(p) = D0 + p D1 */
static const double D1[3][3] = $D1;
static const double B_U[3][3] = $B_u;
static const double B_INV[3][3] = $B_inv;  /* (M^-1 B_u)^-1 */

static const double PI = 3.141592653589793;

/* Floored modulo (the sign of b), as numpy's mod. */
static double floor_mod(double a, double b)
{
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0.0) != (m < 0.0)) {
            m += b;
        }
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* The continuous tangent heading along the unwrapped arc length [rad]: psi_c on an open
 * path; on a closed one psi_c(s - n length) + n Theta, n = floor(s / length), Theta the
 * heading gained over one pass, with the segment looked up on s - n length. */
static double path_heading_lift(double s)
{
    double n = 0.0, sl = s;
    int i = 0, j;
    if (PFCTL_PATH_CLOSED) {
        n = floor(s / PFCTL_PATH_LENGTH);
        sl = s - n * PFCTL_PATH_LENGTH;
    } else {
        sl = s < 0.0 ? 0.0 : (s > PFCTL_PATH_LENGTH ? PFCTL_PATH_LENGTH : s);
    }
    for (j = 1; j < NSEG; ++j) {
        if (SEG_S0[j] <= sl) {
            i = j;
        }
    }
    return SEG_H0[i] + SEG_KAPPA[i] * (sl - SEG_S0[i])
           + n * (SEG_H0[NSEG - 1] + SEG_KAPPA[NSEG - 1] * SEG_LEN_LAST - SEG_H0[0]);
}

static double sign_of(double x) { return (double)((x > 0.0) - (x < 0.0)); }

/* sin(x)/x and its derivative, with the series below 1e-4 as pfctl's ad.sinc. */
static double sinc_val(double x)
{
    return fabs(x) < 1e-4 ? 1.0 - x * x / 6.0 : sin(x) / x;
}

static double sinc_der(double x)
{
    return fabs(x) < 1e-4 ? -x / 3.0 + x * x * x / 30.0 : (x * cos(x) - sin(x)) / (x * x);
}

static double path_wrap(double s)
{
    if (PFCTL_PATH_CLOSED) {
        return floor_mod(s, PFCTL_PATH_LENGTH);
    }
    return s < 0.0 ? 0.0 : (s > PFCTL_PATH_LENGTH ? PFCTL_PATH_LENGTH : s);
}

/* Point [m], tangent heading [rad] (not wrapped) and curvature [1/m] at arc length s. */
static void path_eval(double s, double *px, double *py, double *psi_c, double *kappa)
{
    double sw = path_wrap(s);
    int i = 0, j;
    double sig, half, sc, mid;
    for (j = 1; j < NSEG; ++j) {
        if (SEG_S0[j] <= sw) {
            i = j;
        }
    }
    sig = sw - SEG_S0[i];
    half = 0.5 * SEG_KAPPA[i] * sig;
    sc = half == 0.0 ? 1.0 : sin(half) / half;
    mid = SEG_H0[i] + half;
    *px = SEG_X0[i] + sig * sc * cos(mid);
    *py = SEG_Y0[i] + sig * sc * sin(mid);
    *psi_c = SEG_H0[i] + SEG_KAPPA[i] * sig;
    *kappa = SEG_KAPPA[i];
}

$helpers
static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static void mat_vec(const double A[3][3], const double x[3], double y[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        y[i] = A[i][0] * x[0] + A[i][1] * x[1] + A[i][2] * x[2];
    }
}

int pfctl_law(double t, const double eta[3], const double nu[3],
              const double xc[PFCTL_NX], double tau[3], double xc_dot[PFCTL_NX])
{
    int i, j, code = PFCTL_OK;
    double px, py, psi_c, kappa;
    double dx, dy, cc, sc, s1, y1, pf, cf, sf, u, v, r;
    double sd, e, r_d, dr_d, gy;
    double phi[3], phi_dot[3], z[3], L[3], lam, p, W[3][3], K[3][3], corr[3], tmp[3];
    double tmp2[3], ff[3], uu[3];
    (void)t;
    for (i = 0; i < 3; ++i) {
        tau[i] = 0.0;
    }
    for (i = 0; i < PFCTL_NX; ++i) {
        xc_dot[i] = 0.0;
    }
    if (!all_finite(eta, 3) || !all_finite(nu, 3) || !all_finite(xc, PFCTL_NX)) {
        return PFCTL_NONFINITE;
    }
    u = nu[0];
    v = nu[1];
    r = nu[2];

    /* Serret-Frenet errors relative to the target at s */
    path_eval(xc[PFCTL_XC_S], &px, &py, &psi_c, &kappa);
    dx = eta[0] - px;
    dy = eta[1] - py;
    cc = cos(psi_c);
    sc = sin(psi_c);
    s1 = cc * dx + sc * dy;
    y1 = -sc * dx + cc * dy;
    pf = eta[2] - path_heading_lift(xc[PFCTL_XC_S]) - 2.0 * PI * xc[PFCTL_XC_K0];
    cf = cos(pf);
    sf = sin(pf);

$guidance_block
    phi[0] = U_D;
    phi[1] = V_D;
    phi[2] = r_d;
    phi_dot[0] = 0.0;
    phi_dot[1] = 0.0;
    phi_dot[2] = dr_d;
    for (i = 0; i < 3; ++i) {
        z[i] = nu[i] - phi[i];
    }

    /* coupling row L = dV/dx g2 (g_y = y1 - e delta_y / gamma from the guidance) */
    L[0] = s1 * cf + gy * sf;
    L[1] = -s1 * sf + gy * cf;
    L[2] = e / GAMMA;

    /* gain scheduled on the measured surge speed, clipped to the design range */
    if (u < PFCTL_P_MIN || u > PFCTL_P_MAX) {
        code |= PFCTL_SPEED_RANGE;
    }
    p = u < PFCTL_P_MIN ? PFCTL_P_MIN : (u > PFCTL_P_MAX ? PFCTL_P_MAX : u);
    lam = (p - PFCTL_P_MIN) / (PFCTL_P_MAX - PFCTL_P_MIN);
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            W[i][j] = (1.0 - lam) * W_MIN[i][j] + lam * W_MAX[i][j];
        }
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            K[i][j] = W[i][0] * P[0][j] + W[i][1] * P[1][j] + W[i][2] * P[2][j];
        }
    }

    /* (P^-1 Kz z + P^-1 L^T) / (2 mu) */
    mat_vec(P_INV_KZ, z, tmp);
    mat_vec(P_INV, L, tmp2);
    for (i = 0; i < 3; ++i) {
        corr[i] = (tmp[i] + tmp2[i]) / (2.0 * MU);
    }
$law_block
    mat_vec(B_U, uu, tau);
$post_tau_block
    xc_dot[PFCTL_XC_S] = sd;
    if (!PFCTL_PATH_CLOSED && ((xc[PFCTL_XC_S] >= PFCTL_PATH_LENGTH && sd > 0.0)
                               || (xc[PFCTL_XC_S] <= 0.0 && sd < 0.0))) {
        xc_dot[PFCTL_XC_S] = 0.0; /* the target stops at the ends of an open path */
    }
    if (!all_finite(tau, 3) || !all_finite(xc_dot, PFCTL_NX)) {
        for (i = 0; i < 3; ++i) {
            tau[i] = 0.0;
        }
        for (i = 0; i < PFCTL_NX; ++i) {
            xc_dot[i] = 0.0;
        }
        return PFCTL_NONFINITE;
    }
    if (fabs(y1) > PFCTL_R_Y || fabs(s1) > PFCTL_R_S) {
        code |= PFCTL_OUTSIDE_REGION;
    }
    return code;
}

int pfctl_step(double dt, const double eta[3], const double nu[3],
               double xc[PFCTL_NX], double tau[3])
{
    double xc_dot[PFCTL_NX], s_new;
    int i, code;
    if (!isfinite(dt) || dt < 0.0) {
        for (i = 0; i < 3; ++i) {
            tau[i] = 0.0;
        }
        return PFCTL_BAD_STEP;
    }
    code = pfctl_law(0.0, eta, nu, xc, tau, xc_dot);
    if (code & PFCTL_NONFINITE) {
        return code;
    }
    s_new = xc[PFCTL_XC_S] + dt * xc_dot[PFCTL_XC_S];
    if (!PFCTL_PATH_CLOSED) {
        if (xc_dot[PFCTL_XC_S] > 0.0 && s_new > PFCTL_PATH_LENGTH) {
            s_new = PFCTL_PATH_LENGTH;
        }
        if (xc_dot[PFCTL_XC_S] < 0.0 && s_new < 0.0) {
            s_new = 0.0;
        }
    }
$step_block
    xc[PFCTL_XC_S] = s_new;
    return code;
}

static double dist2(double s, double x, double y)
{
    double px, py, psi_c, kappa, ex, ey;
    path_eval(s, &px, &py, &psi_c, &kappa);
    ex = px - x;
    ey = py - y;
    return ex * ex + ey * ey;
}

void pfctl_init(const double eta[3], const double nu[3], double xc[PFCTL_NX])
{
    const double res = $resolution, golden = $golden_ratio;
    double nd = PFCTL_PATH_LENGTH / res, step, best = 0.0, lo, hi, a, b;
    long n, k, jbest = 0;
    int i;
    for (i = 0; i < PFCTL_NX; ++i) {
        xc[i] = 0.0;
    }
    if (!all_finite(eta, 2)) {
        return;
    }
    if (nd < $min_points.0) {
        nd = $min_points.0;
    }
    if (nd > $max_points.0) {
        nd = $max_points.0;
    }
    n = (long)nd;
    step = PFCTL_PATH_LENGTH / (double)n;
    for (k = 0; k <= n; ++k) {
        double sk = k < n ? (double)k * step : PFCTL_PATH_LENGTH;
        double d2 = dist2(sk, eta[0], eta[1]);
        if (k == 0 || d2 < best) {
            best = d2;
            jbest = k;
        }
    }
    lo = jbest > 0 ? (double)(jbest - 1) * step : 0.0;
    hi = jbest + 1 < n ? (double)(jbest + 1) * step : PFCTL_PATH_LENGTH;
    for (i = 0; i < $golden_iterations; ++i) {
        a = hi - golden * (hi - lo);
        b = lo + golden * (hi - lo);
        if (dist2(a, eta[0], eta[1]) < dist2(b, eta[0], eta[1])) {
            hi = b;
        } else {
            lo = a;
        }
    }
    xc[PFCTL_XC_S] = 0.5 * (lo + hi);
    if (isfinite(eta[2])) {
        xc[PFCTL_XC_K0] = floor((eta[2] - path_heading_lift(xc[PFCTL_XC_S]) + PI) / (2.0 * PI));
    }
$init_block

}
""")

GUIDANCE = r"""
    {
        /* kappa is constant on each segment */
        double dkappa_ds = 0.0, ds1, dy1, dpf, dkap, dsd;
        double ay, d, dd, a, da, sq, delta, ddelta, g, q, dq, dg, de;
        double ydd, dydd, ddot, dddot, w, dw, h, dh, sigma, dsigma;
        /* virtual target, and the error kinematics along the measured nu */
        sd = K1 * s1 + U_D * cf - V_D * sf;
        ds1 = -sd * (1.0 - kappa * y1) + u * cf - v * sf;
        dy1 = -kappa * sd * s1 + u * sf + v * cf;
        dpf = r - kappa * sd;
        dkap = dkappa_ds * sd;
        dsd = K1 * ds1 + (-U_D * sf - V_D * cf) * dpf;

        /* approach angle delta(y1), delta'(y1) = g and their rates */
        ay = fabs(y1);
        d = ay + EPS;
        dd = sign_of(y1) * dy1;
        a = THETA_A * y1 / d;
        da = THETA_A * (dy1 * d - y1 * dd) / (d * d);
        sq = sqrt(1.0 - a * a);
        delta = -BETA + APPROACH_SIGN * asin(a);
        ddelta = APPROACH_SIGN * da / sq;
        q = d * d * sq;
        dq = 2.0 * d * dd * sq - d * d * a * da / sq;
        g = APPROACH_SIGN * THETA_A * EPS / q;
        dg = -APPROACH_SIGN * THETA_A * EPS * dq / (q * q);
        e = pf - delta;
        de = dpf - ddelta;

        /* desired yaw rate r_d and its exact total derivative */
        ydd = -kappa * sd * s1 + U_D * sf + V_D * cf;
        dydd = -(dkap * sd * s1 + kappa * dsd * s1 + kappa * sd * ds1)
               + (U_D * cf - V_D * sf) * dpf;
        ddot = g * ydd;
        dddot = dg * ydd + g * dydd;
        w = 0.5 * (pf + delta) + BETA;
        dw = 0.5 * (dpf + ddelta);
        h = 0.5 * e;
        dh = 0.5 * de;
        sigma = cos(w) * sinc_val(h);
        dsigma = -sin(w) * dw * sinc_val(h) + cos(w) * sinc_der(h) * dh;
        r_d = kappa * sd + ddot - K2 * e - GAMMA * y1 * VD_NORM * sigma;
        dr_d = dkap * sd + kappa * dsd + dddot - K2 * de
               - GAMMA * VD_NORM * (dy1 * sigma + y1 * dsigma);
        gy = y1 - e * g / GAMMA;
    }"""

INIT_NO_OBSERVER = r"""    (void)nu; /* no velocity-observer state */"""

EULER_STEP = r"""
    for (i = 0; i < PFCTL_NX; ++i) {
        xc[i] += dt * xc_dot[i];
    }"""

FEEDFORWARD = r"""
    /* feedforward law: u = K z + B^-1 (phi_dot - A(p) phi - corr), A(p) = -M^-1 D(p) */
    {
        double Dp[3][3], A[3][3], Aphi[3], Kz_[3];
        int k;
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                Dp[i][j] = D0[i][j] + p * D1[i][j];
            }
        }
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                A[i][j] = 0.0;
                for (k = 0; k < 3; ++k) {
                    A[i][j] += M_INV[i][k] * Dp[k][j];
                }
                A[i][j] = -A[i][j];
            }
        }
        mat_vec((const double (*)[3])A, phi, Aphi);
        for (i = 0; i < 3; ++i) {
            ff[i] = phi_dot[i] - Aphi[i] - corr[i];
        }
        mat_vec((const double (*)[3])K, z, Kz_);
        mat_vec(B_INV, ff, tmp);
        for (i = 0; i < 3; ++i) {
            uu[i] = Kz_[i] + tmp[i];
        }
    }"""

PAPER = r"""
    /* the paper's law: u = K nu + B^-1 (phi_dot - corr) */
    {
        double Knu[3];
        for (i = 0; i < 3; ++i) {
            ff[i] = phi_dot[i] - corr[i];
        }
        mat_vec((const double (*)[3])K, nu, Knu);
        mat_vec(B_INV, ff, tmp);
        for (i = 0; i < 3; ++i) {
            uu[i] = Knu[i] + tmp[i];
        }
        (void)D0;
        (void)D1;
        (void)M_INV;
    }"""


def _num(x: float) -> str:
    """A C double literal that round-trips exactly."""
    r = repr(float(x))
    if r in ("inf", "-inf", "nan"):
        raise ValueError(f"non-finite number {r} in an exported controller")
    return r if any(c in r for c in ".e") else r + ".0"


def _list(xs) -> str:
    return ", ".join(_num(x) for x in xs)


def _mat(m) -> str:
    return "{" + ", ".join("{" + _list(row) + "}" for row in m) + "}"


def _comment(lines) -> str:
    return "\n".join(" * " + x for x in lines)


def render(numbers: dict, prov) -> dict:
    """``{file name: text}`` of the C controller for ``numbers`` (:func:`law_numbers`)."""
    g, path, gains, model = (numbers[k] for k in ("guidance", "path", "gains", "model"))
    lim, init, sched = numbers["limits"], numbers["init"], numbers["scheduling"]
    law = numbers["law"]
    if law not in ("feedforward", "paper", "feedforward_current"):
        raise ValueError(f"no C template for the law {law!r}")
    cur = law == "feedforward_current"
    common = dict(
        comment=_comment(prov.header_lines("C99 path-following controller")),
        spec_sha=prov.spec_sha256, version=prov.pfctl_version, format=FORMAT,
        certified=1 if prov.certified else 0, law=law, nx=len(numbers["states"]),
        xc_defs=c_current.XC_DEFS if cur else "",
        step_doc=(c_current.STEP_DOC if cur else "any other states by explicit Euler."),
        init_doc=c_current.INIT_DOC if cur else "nu is not used (no velocity-observer state).",
        p_min=_num(sched["p_min"]), p_max=_num(sched["p_max"]), R_y=_num(lim["R_y"]),
        R_s=_num(lim["R_s"]), length=_num(path["length"]), closed=int(path["closed"]))
    header = HEADER.substitute(common)
    src = dict(common, nseg=len(path["s0"]), s0=_list(path["s0"]), x0=_list(path["x0"]),
               y0=_list(path["y0"]), h0=_list(path["h0"]), kappa=_list(path["kappa"]),
               seg_len_last=_num(path["seg_len"][-1]),
               **{k: _num(g[k]) for k in ("K1", "K2", "theta_a", "eps", "gamma", "u_d",
                                          "v_d", "approach_sign", "beta", "V_d")},
               **{k: _mat(gains[k]) for k in ("W_min", "W_max", "P", "P_inv", "P_inv_Kz")},
               mu=_num(gains["mu"]),
               **{k: _mat(model[k]) for k in ("M_inv", "D0", "D1", "B_u", "B_inv")},
               law_block=PAPER if law == "paper" else FEEDFORWARD,
               guidance_block=c_current.GUIDANCE if cur else GUIDANCE,
               helpers=(Template(c_current.CONSTANTS).substitute(
                   {k: _num(v) for k, v in numbers["current"].items()}, M=_mat(model["M"]))
                   + c_current.HELPERS if cur else ""),
               post_tau_block=c_current.POST_TAU if cur else "",
               step_block=c_current.STEP if cur else EULER_STEP,
               init_block=c_current.INIT if cur else INIT_NO_OBSERVER,
               resolution=_num(init["resolution"]), golden_ratio=_num(init["golden_ratio"]),
               min_points=int(init["min_points"]), max_points=int(init["max_points"]),
               golden_iterations=int(init["golden_iterations"]))
    return {"pfctl_controller.h": header, "pfctl_controller.c": SOURCE.substitute(src)}
