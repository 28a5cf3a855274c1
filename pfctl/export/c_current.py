"""C blocks of the current-compensating law (``feedforward_current``, docs/theory.md sec. 9)
for the templates of :mod:`pfctl.export.c`.

The crab-angle kinematic law is written once, on forward-mode dual numbers (a value and a
rate, ``struct dn``), so that ``phi_dot`` is its exact total derivative as in
:func:`pfctl.current.command`: one value pass gives ``s_dot``, ``c_s``, ``c_y``, the
second pass differentiates ``r_d`` along the estimated motion. ``pfctl_step`` advances the
observer by the exact solution of its linear equations over ``dt`` with the measured
position and ``R(psi) [u, v]`` held (zero-order hold), ``e^{A_o dt}`` in closed form.
The force-bias observer (sec. 9.11, :mod:`pfctl.bias`) follows ``tau``: the law subtracts
its saturated estimate, ``xc_dot`` carries its rates, and ``pfctl_step`` advances it
exactly with ``nu`` and ``tau`` held (the same 2 x 2 system per body axis in
``(nu_hat_i, b_hat_i)``, gains ``l1``, ``l2``). No I/O.
"""

from __future__ import annotations

XC_DEFS = """#define PFCTL_XC_Q_HAT 2  /* xc[2], xc[3]: observer position q_hat (NED) [m] */
#define PFCTL_XC_V_HAT 4  /* xc[4], xc[5]: current estimate V_hat (NED) [m/s] */
#define PFCTL_XC_NU_HAT 6 /* xc[6..8]: bias observer's velocity nu_hat [m/s, m/s, rad/s] */
#define PFCTL_XC_B_HAT 9  /* xc[9..11]: bias estimate b_hat = M^-1 f_hat [m/s^2, m/s^2, rad/s^2]
                           * (body frame; the force estimate is f_hat = M b_hat) */
"""

STEP_DOC = ("the current observer (q_hat, V_hat) by the exact solution of its\n"
            " * linear equations over dt with q = eta[0..1] and R(psi) [u, v] held, and the\n"
            " * force-bias observer (nu_hat, b_hat) likewise with nu and tau held.")
INIT_DOC = ("the current observer q_hat = (eta[0], eta[1]),\n"
            " * V_hat = 0; the force-bias observer nu_hat = nu, b_hat = 0 (its error starts\n"
            " * at 0, so b_hat stays 0 until a force acts; a non-finite nu gives nu_hat = 0).")

CONSTANTS = """
/* ---- current law: saturation of the estimate and observer gains --------------------- */
static const double SAT_R0 = $r0;  /* design.current_max [m/s] */
static const double SAT_R1 = $r1;  /* bound of the saturated estimate [m/s] */
static const double OBS_K1 = $k1;  /* [1/s] */
static const double OBS_K2 = $k2;  /* [1/s^2] */
/* force-bias observer (docs/theory.md sec. 9.11) */
static const double BIAS_ON = $bias_enabled;  /* 0: states frozen, b_hat unused */
static const double BIAS_L1 = $l1;  /* [1/s] */
static const double BIAS_L2 = $l2;  /* [1/s^2] */
static const double BIAS_F0[3] = {$f0_X, $f0_Y, $f0_N};  /* covered bias [N, N, N m] */
static const double M_RB[3][3] = $M;  /* the law's inertia M [kg, kg m, kg m^2] */
"""

HELPERS = r"""
/* ---- dual numbers: value and rate --------------------------------------------------- */
typedef struct {
    double v, d;
} dn;

static dn dn_m(double v, double d) { dn r; r.v = v; r.d = d; return r; }
static dn dn_add(dn a, dn b) { return dn_m(a.v + b.v, a.d + b.d); }
static dn dn_sub(dn a, dn b) { return dn_m(a.v - b.v, a.d - b.d); }
static dn dn_mul(dn a, dn b) { return dn_m(a.v * b.v, a.d * b.v + a.v * b.d); }
static dn dn_div(dn a, dn b) { return dn_m(a.v / b.v, (a.d * b.v - a.v * b.d) / (b.v * b.v)); }
static dn dn_k(dn a, double k) { return dn_m(k * a.v, k * a.d); }
static dn dn_addc(dn a, double c) { return dn_m(a.v + c, a.d); }
static dn dn_sin(dn a) { return dn_m(sin(a.v), cos(a.v) * a.d); }
static dn dn_cos(dn a) { return dn_m(cos(a.v), -sin(a.v) * a.d); }
static dn dn_sqrt(dn a) { double r = sqrt(a.v); return dn_m(r, 0.5 * a.d / r); }
static dn dn_asin(dn a) { return dn_m(asin(a.v), a.d / sqrt(1.0 - a.v * a.v)); }
static dn dn_abs(dn a) { return dn_m(fabs(a.v), sign_of(a.v) * a.d); }
static dn dn_tanh(dn a) { double t = tanh(a.v); return dn_m(t, (1.0 - t * t) * a.d); }
static dn dn_sinc(dn a) { return dn_m(sinc_val(a.v), sinc_der(a.v) * a.d); }

/* S(V) = sigma(|V|) V / |V|: identity inside SAT_R0, tanh towards SAT_R1 beyond. */
static void saturate(dn vx, dn vy, dn *ux, dn *uy)
{
    dn q = dn_add(dn_mul(vx, vx), dn_mul(vy, vy)), f;
    if (q.v > SAT_R0 * SAT_R0) {
        dn rr = dn_sqrt(q);
        double w = SAT_R1 - SAT_R0;
        f = dn_div(dn_addc(dn_k(dn_tanh(dn_k(dn_addc(rr, -SAT_R0), 1.0 / w)), w), SAT_R0),
                   rr);
    } else {
        f = dn_m(1.0, 0.0);
    }
    *ux = dn_mul(f, vx);
    *uy = dn_mul(f, vy);
}

/* The crab-angle kinematic law at (s1, y1, psi_f, kappa, psi_c) with the saturated
 * estimate (vx, vy): out = {r_d, s_dot, e, g_y, c_s, c_y}. */
static void crab_law(dn s1, dn y1, dn pf, dn kap, dn pc, dn vx, dn vy, dn out[6])
{
    dn cc = dn_cos(pc), sc = dn_sin(pc), cf = dn_cos(pf), sf = dn_sin(pf);
    dn c_s = dn_add(dn_mul(cc, vx), dn_mul(sc, vy));
    dn c_y = dn_sub(dn_mul(cc, vy), dn_mul(sc, vx));
    dn rho = dn_div(c_y, dn_m(VD_NORM, 0.0));
    dn sd = dn_add(dn_add(dn_k(s1, K1), dn_sub(dn_k(cf, U_D), dn_k(sf, V_D))), c_s);
    dn d = dn_addc(dn_abs(y1), EPS);
    dn sg = dn_div(dn_k(y1, THETA_A), d);
    dn den = dn_addc(dn_mul(rho, sg), 1.0);
    dn a = dn_div(dn_add(rho, sg), den);
    dn root = dn_sqrt(dn_sub(dn_m(1.0, 0.0), dn_mul(a, a)));
    dn delta = dn_sub(dn_m(-BETA, 0.0), dn_asin(a));
    dn den2 = dn_mul(den, den);
    dn d_y = dn_k(dn_div(dn_k(dn_sub(dn_m(1.0, 0.0), dn_mul(rho, rho)), THETA_A * EPS),
                         dn_mul(den2, dn_mul(dn_mul(d, d), root))), -1.0);
    dn d_rho = dn_k(dn_div(dn_sub(dn_m(1.0, 0.0), dn_mul(sg, sg)), dn_mul(den2, root)), -1.0);
    dn e = dn_sub(pf, delta);
    dn ydd = dn_add(dn_add(dn_k(dn_mul(dn_mul(kap, sd), s1), -1.0),
                           dn_add(dn_k(sf, U_D), dn_k(cf, V_D))), c_y);
    dn ddot = dn_sub(dn_mul(d_y, ydd),
                     dn_div(dn_mul(dn_mul(d_rho, kap), dn_mul(sd, c_s)), dn_m(VD_NORM, 0.0)));
    dn sigma = dn_mul(dn_cos(dn_addc(dn_k(dn_add(pf, delta), 0.5), BETA)),
                      dn_sinc(dn_k(e, 0.5)));
    out[0] = dn_sub(dn_sub(dn_add(dn_mul(kap, sd), ddot), dn_k(e, K2)),
                    dn_k(dn_mul(y1, sigma), GAMMA * VD_NORM));
    out[1] = sd;
    out[2] = e;
    out[3] = dn_sub(y1, dn_div(dn_mul(e, d_y), dn_m(GAMMA, 0.0)));
    out[4] = c_s;
    out[5] = c_y;
}

/* e^{A t} of A = [[-k1, 1], [-k2, 0]] (closed form; series where (disc t^2) is small). */
static void gains_expm(double k1, double k2, double t, double E[2][2])
{
    double m = -0.5 * k1, disc = 0.25 * k1 * k1 - k2, x = disc * t * t;
    double c, s, em = exp(m * t);
    if (fabs(x) < 1e-4) {
        c = 1.0 + x / 2.0 + x * x / 24.0 + x * x * x / 720.0;
        s = t * (1.0 + x / 6.0 + x * x / 120.0 + x * x * x / 5040.0);
    } else if (disc > 0.0) {
        double w = sqrt(disc);
        c = cosh(w * t);
        s = sinh(w * t) / w;
    } else {
        double w = sqrt(-disc);
        c = cos(w * t);
        s = sin(w * t) / w;
    }
    E[0][0] = em * (c - 0.5 * k1 * s);
    E[0][1] = em * s;
    E[1][0] = -em * k2 * s;
    E[1][1] = em * (c + 0.5 * k1 * s);
}

static void observer_expm(double t, double E[2][2]) { gains_expm(OBS_K1, OBS_K2, t, E); }

/* per-axis saturation of the bias estimate: f inside f0, f0 + w tanh((|f| - f0)/w) beyond,
 * w = 0.2 f0 (below f1 = 1.2 f0) */
static double bias_saturate(double f, double f0)
{
    double a = fabs(f), w = 0.2 * f0;
    if (a <= f0) {
        return f;
    }
    return (f > 0.0 ? 1.0 : -1.0) * (f0 + w * tanh((a - f0) / w));
}

/* M^-1 (tau - D(u) nu) of the law's model, D(u) = D0 + u D1 at the measured surge speed */
static void model_accel(const double tau[3], const double nu[3], double acc[3])
{
    double Dn[3], rhs[3];
    int i, j;
    for (i = 0; i < 3; ++i) {
        Dn[i] = 0.0;
        for (j = 0; j < 3; ++j) {
            Dn[i] += (D0[i][j] + nu[0] * D1[i][j]) * nu[j];
        }
        rhs[i] = tau[i] - Dn[i];
    }
    for (i = 0; i < 3; ++i) {
        acc[i] = M_INV[i][0] * rhs[0] + M_INV[i][1] * rhs[1] + M_INV[i][2] * rhs[2];
    }
}
"""

GUIDANCE = r"""
    {
        /* current law (docs/theory.md sec. 9): observer rates, saturated estimate, crab
         * angle; phi_dot along the estimated motion (measured nu, the estimate for V_c) */
        double qt[2], vel[2], ds1, dy1;
        dn ux, uy, base[6], rd[6];
        qt[0] = eta[0] - xc[2];
        qt[1] = eta[1] - xc[3];
        vel[0] = cos(eta[2]) * u - sin(eta[2]) * v;
        vel[1] = sin(eta[2]) * u + cos(eta[2]) * v;
        for (i = 0; i < 2; ++i) {
            xc_dot[2 + i] = vel[i] + xc[4 + i] + OBS_K1 * qt[i];
            xc_dot[4 + i] = OBS_K2 * qt[i];
        }
        saturate(dn_m(xc[4], xc_dot[4]), dn_m(xc[5], xc_dot[5]), &ux, &uy);
        crab_law(dn_m(s1, 0.0), dn_m(y1, 0.0), dn_m(pf, 0.0), dn_m(kappa, 0.0),
                 dn_m(psi_c, 0.0), dn_m(ux.v, 0.0), dn_m(uy.v, 0.0), base);
        sd = base[1].v;
        ds1 = -sd * (1.0 - kappa * y1) + u * cf - v * sf + base[4].v;
        dy1 = -kappa * sd * s1 + u * sf + v * cf + base[5].v;
        /* kappa is constant on each segment: kappa_dot = 0 */
        crab_law(dn_m(s1, ds1), dn_m(y1, dy1), dn_m(pf, r - kappa * sd), dn_m(kappa, 0.0),
                 dn_m(psi_c, kappa * sd), ux, uy, rd);
        r_d = base[0].v;
        dr_d = rd[0].d;
        e = base[2].v;
        gy = base[3].v;
        (void)APPROACH_SIGN;
    }"""

STEP = r"""
    {
        /* observer: x = (q_hat_i, V_hat_i) obeys x' = A x + b with b held, A Hurwitz:
         * x(dt) = x* + e^{A dt} (x(0) - x*), x* = (q_i, -vel_i) */
        double E[2][2], vel[2], x0, x1;
        vel[0] = cos(eta[2]) * nu[0] - sin(eta[2]) * nu[1];
        vel[1] = sin(eta[2]) * nu[0] + cos(eta[2]) * nu[1];
        observer_expm(dt, E);
        for (i = 0; i < 2; ++i) {
            x0 = xc[2 + i] - eta[i];
            x1 = xc[4 + i] + vel[i];
            xc[2 + i] = eta[i] + E[0][0] * x0 + E[0][1] * x1;
            xc[4 + i] = -vel[i] + E[1][0] * x0 + E[1][1] * x1;
        }
    }"""

STEP += r"""
    if (BIAS_ON != 0.0) {
        /* bias observer: per body axis x = (nu_hat_i, b_hat_i) obeys x' = A_b x + c with
         * nu and tau held: x(dt) = x* + e^{A_b dt} (x(0) - x*), x* = (nu_i, -a_i),
         * a = M^-1 (tau - D(u) nu) */
        double Eb[2][2], acc[3], x0, x1;
        model_accel(tau, nu, acc);
        gains_expm(BIAS_L1, BIAS_L2, dt, Eb);
        for (i = 0; i < 3; ++i) {
            x0 = xc[PFCTL_XC_NU_HAT + i] - nu[i];
            x1 = xc[PFCTL_XC_B_HAT + i] + acc[i];
            xc[PFCTL_XC_NU_HAT + i] = nu[i] + Eb[0][0] * x0 + Eb[0][1] * x1;
            xc[PFCTL_XC_B_HAT + i] = -acc[i] + Eb[1][0] * x0 + Eb[1][1] * x1;
        }
    }"""

POST_TAU = r"""
    if (BIAS_ON != 0.0) {
        /* integral action (sec. 9.11): tau_cmd = B_u u - S(M b_hat); the bias observer's
         * rates nu_hat' = M^-1 (tau_cmd - D(u) nu) + b_hat + l1 (nu - nu_hat),
         * b_hat' = l2 (nu - nu_hat) */
        double acc[3], fh[3], ev;
        int k;
        mat_vec(M_RB, xc + PFCTL_XC_B_HAT, fh);
        for (k = 0; k < 3; ++k) {
            tau[k] -= bias_saturate(fh[k], BIAS_F0[k]);
        }
        model_accel(tau, nu, acc);
        for (k = 0; k < 3; ++k) {
            ev = nu[k] - xc[PFCTL_XC_NU_HAT + k];
            xc_dot[PFCTL_XC_NU_HAT + k] = acc[k] + xc[PFCTL_XC_B_HAT + k] + BIAS_L1 * ev;
            xc_dot[PFCTL_XC_B_HAT + k] = BIAS_L2 * ev;
        }
    }"""

INIT = r"""    xc[2] = eta[0];
    xc[3] = eta[1];
    if (all_finite(nu, 3)) { /* the bias observer starts without error: nu_hat = nu */
        for (i = 0; i < 3; ++i) {
            xc[PFCTL_XC_NU_HAT + i] = nu[i];
        }
    }"""
