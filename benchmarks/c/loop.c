/* The C baseline of benchmarks/bench_engine.py: the loop of kneelab's engine
 * (src/kneelab/engine/template.py) for one 10 s run of each built-in controller, written as plain
 * C for gcc -O2 with everything that is fixed for this workload known at compile time: a C twin
 * per controller, so that each of kneelab's batch lines is timed against the same work.
 *
 *   plant:      the paper's Table I leg, gravity "up" (the inverted convention):
 *               M = [[I1 + m1 r1^2 + m2 L1^2, k cos(q1-q2)], [k cos(q1-q2), I2 + m2 r2^2]],
 *               C qd = [k sin(q1-q2) qd2^2, -k sin(q1-q2) qd1^2], k = m2 L1 r2,
 *               G = -g [(m1 r1 + m2 L1) sin q1, m2 r2 sin q2],   M qdd + C qd + G + F = tau
 *   reference:  q_d = 0.5 sin(t) on both links (kneelab's Sine with frequency 1/(2 pi))
 *   controllers: kneelab's kernels with their default parameters (the section "The controllers"
 *               below): backstepping (BC, vector form, gains 9, 9, 9, 9), adaptive backstepping,
 *               computed torque, sliding mode, backstepping sliding mode with its observer, PID,
 *               the impedance FSM; sampled at every step (control period = dt) and held
 *               (zero-order hold), saturated at +-100 N m; perfect sensors, or kneelab's noisy ones
 *   load:       constant F; it and the initial state are arguments
 *   integrator: classical RK4, dt = 1 ms; a run stops if a state is not finite or |qd| > 100
 *   metrics:    kneelab's accumulator (template.py's `acc`, 14 doubles): sums of e^2, max |e|,
 *               sums of tau^2, sum of ((tau_k - tau_{k-1})/T)^2 and its count, saturated
 *               counts, samples, divergence time (NaN if none), sum of the knee's (e1 - e2)^2
 *
 * Entry points, loaded with ctypes by the benchmark (cc -O2 -ffp-contract=off -shared -fPIC: no fused
 * multiply-add, as numba compiles), for each controller
 * NAME in bc, abc, ct, smc, bsmc, pid, imp (ENTRIES below):
 *   NAME_run       metrics only (compare with kneelab.simulate_batch, which logs nothing)
 *   NAME_run_noisy metrics only, with kneelab's noisy sensors (position noise from kneelab's random
 *                  stream, differentiated velocity): a controller's model is then evaluated at y,
 *                  apart from the plant's at x
 * and bc_run_log, BC that also logs every sample into caller-provided row-major arrays, as
 * simulate() does. The paper's per-link form (kneelab.scenarios.paper("bc") and paper("abc"): the
 * law's algebraic loop with the plant solved exactly, kneelab.engine._core.resolve) has its own
 * twins, NAME in bcpl, abcpl (perfect sensors only):
 *   NAME_run       metrics only, the paper's gains (and, for ABC, its gamma and law) compiled in
 *   NAME_run_gains metrics only, the gains given per call (a gain sweep: kneelab's simulate_batch
 *                  with params={"gains": ...})
 *   NAME_run_log   metrics and every sample logged, as bc_run_log.
 * All return the number of steps taken before a divergence, or -1 for a completed run, and leave
 * the final state in out_x. The benchmark checks that every one gives kneelab's final state and
 * metrics bit for bit before it times anything.
 *
 * Where it differs from a literal transcription of the template (all exact rewrites): the
 * controller and the first RK4 stage share one evaluation of M(q) and C qd + G at x_k when the
 * sensors are perfect; each derivative evaluation computes sin q1, sin q2 and sin/cos(q1 - q2)
 * once (gcc merges the last two into one sincos call); constants of a run (PID's filter
 * coefficient) are computed before the loop; the accumulators live in registers; and 1/det, 1/T
 * are multiplied instead of divided, as kneelab does.
 */
#include <math.h>
#include <stdint.h>

#if defined(__GNUC__)
#define HOT static inline __attribute__((always_inline))
#else
#define HOT static inline
#endif

/* Table I */
#define M1 5.28
#define M2 2.23
#define I1 0.033
#define I2 0.033
#define L1 0.302
#define R1 0.236
#define R2 0.189
#define GRAV 9.81

/* the run */
#define DT 1e-3
#define NSUB 1 /* RK4 steps per control sample */
#define TC (NSUB * DT)
#define LIM 100.0
#define VMAX 100.0
#define AMP 0.5
#define TWO_PI 6.283185307179586
#define OMEGA (TWO_PI * (1.0 / TWO_PI)) /* as kneelab computes it: 2 pi f, f = 1/(2 pi) */

static const double KC = M2 * L1 * R2;                   /* k */
static const double M11 = I1 + M1 * R1 * R1 + M2 * L1 * L1; /* constant inertia terms */
static const double M22 = I2 + M2 * R2 * R2;
static const double G1 = (M1 * R1 + M2 * L1) * GRAV;     /* gravity "up": s = +1 */
static const double G2 = M2 * R2 * GRAV;

/* M12, the bias n = C qd + G and their parts at one state: the only state-dependent part of the
 * dynamics (h = k sin(q1 - q2); sin q1, sin q2 for gravity alone) */
typedef struct {
    double m12, n1, n2, h, s1, s2;
} Terms;

HOT Terms terms(double q1, double q2, double v1, double v2) {
    double d = q1 - q2;
    double sd = sin(d), cd = cos(d); /* one sincos */
    Terms T;
    T.h = KC * sd;
    T.s1 = sin(q1);
    T.s2 = sin(q2);
    T.m12 = KC * cd;
    T.n1 = T.h * v2 * v2 - G1 * T.s1;
    T.n2 = -T.h * v1 * v1 - G2 * T.s2;
    return T;
}

/* qdd = M^-1 (u - n), u = tau - F */
HOT void solve(Terms T, double u1, double u2, double *a1, double *a2) {
    double b1 = u1 - T.n1, b2 = u2 - T.n2;
    double inv = 1.0 / (M11 * M22 - T.m12 * T.m12);
    *a1 = (M22 * b1 - T.m12 * b2) * inv;
    *a2 = (M11 * b2 - T.m12 * b1) * inv;
}

HOT void accel(double q1, double q2, double v1, double v2, double u1, double u2, double *a1, double *a2) {
    solve(terms(q1, q2, v1, v2), u1, u2, a1, a2);
}

HOT double clip(double v) { return v > LIM ? LIM : (v < -LIM ? -LIM : v); }

/* The noisy sensors (bc_run_noisy): kneelab's random stream, SFC64 with state [a, b, c, counter],
 * and its ziggurat normals; the tables (KI, WI, FI, 256 each) are kneelab.engine.rng's, passed in
 * by the caller, so that both sides draw the same numbers. */
typedef struct {
    uint64_t *st;
    const uint64_t *ki;
    const double *wi, *fi;
} Rng;

HOT uint64_t next_u64(uint64_t *s) {
    const uint64_t tmp = s[0] + s[1] + s[3];
    s[0] = s[1] ^ (s[1] >> 11);
    s[1] = s[2] + (s[2] << 3);
    s[2] = ((s[2] << 24) | (s[2] >> 40)) + tmp;
    s[3] += 1;
    return tmp;
}

HOT double next_double(uint64_t *s) { return (double)(next_u64(s) >> 11) * (1.0 / 9007199254740992.0); }

#define ZIG_R 3.6541528853610088

static double normal_slow(Rng g, int idx, uint64_t rabs, double x, int *ok) {
    *ok = 1;
    if (idx == 0) {
        for (;;) {
            double xx = -log1p(-next_double(g.st)) / ZIG_R;
            double yy = -log1p(-next_double(g.st));
            if (yy + yy > xx * xx) return ((rabs >> 8) & 1) ? -(ZIG_R + xx) : ZIG_R + xx;
        }
    }
    if ((g.fi[idx - 1] - g.fi[idx]) * next_double(g.st) + g.fi[idx] < exp(-0.5 * x * x)) return x;
    *ok = 0;
    return 0.0;
}

HOT double standard_normal(Rng g) {
    for (;;) {
        uint64_t r = next_u64(g.st);
        int idx = (int)(r & 0xff);
        r >>= 8;
        uint64_t rabs = (r >> 1) & 0x000fffffffffffffULL;
        double x = (double)(int64_t)rabs * g.wi[idx] * (1.0 - 2.0 * (double)(int64_t)(r & 1));
        if (rabs < g.ki[idx]) return x;
        int ok;
        double v = normal_slow(g, idx, rabs, x, &ok);
        if (ok) return v;
    }
}

/* ---- The controllers: kneelab's kernels (src/kneelab/controllers/) with their default parameters,
 * the same operations in the same order, each a function inlined into the loop. A controller sees
 * the measured state y, the reference sample (the same on both links) and the nominal model at y
 * (which, with perfect sensors, is the plant's first RK4 stage at x, computed once: model_at),
 * keeps its state in a struct of locals, and returns the unsaturated torque (tau1, tau2). */
enum { BC, ABC, ABC10, CT, SMC, BSMC, PID, IMP, BCPL, ABCPL };

typedef struct {
    double qr, qdr, qddr; /* q_d, qd_d, qdd_d: the sine on both links */
} Ref;

typedef struct {
    double z[5]; /* the controller's state (kneelab's state vector, in its order) */
} CState;

HOT Terms model_at(double y1, double y2, double y3, double y4, const Terms *T0, int noisy) {
    return noisy ? terms(y1, y2, y3, y4) : *T0;
}

HOT double unit_sat(double v) { return v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v); } /* min(max(v, -1), 1) */

/* backstepping's shared part (bs_core, vector form): e2 and the torque of BC */
HOT void bs_core(double c1, double c2, double c3, double c4, double y1, double y2, double y3, double y4, Ref r,
                 Terms T, double *e21, double *e22, double *t1, double *t2) {
    double e11 = y1 - r.qr, e12 = y2 - r.qr, ed1 = y3 - r.qdr, ed2 = y4 - r.qdr;
    *e21 = ed1 + c1 * e11;
    *e22 = ed2 + c3 * e12;
    double w1 = r.qddr - c1 * ed1 - e11 - c2 * *e21;
    double w2 = r.qddr - c3 * ed2 - e12 - c4 * *e22;
    *t1 = M11 * w1 + T.m12 * w2 + T.n1;
    *t2 = T.m12 * w1 + M22 * w2 + T.n2;
}

/* "adaptive-backstepping": gains (11, 12, 15, 20), the Lyapunov law, vector form, F^(0) = 0; gamma 50
 * (its default) or 10 (the benchmark's noisy runs). State: F^1, F^2. */
HOT void abc(CState *c, double gamma, double y1, double y2, double y3, double y4, Ref r, Terms T, double *t1,
             double *t2) {
    double e21, e22;
    bs_core(11.0, 12.0, 15.0, 20.0, y1, y2, y3, y4, r, T, &e21, &e22, t1, t2);
    double det = M11 * M22 - T.m12 * T.m12;
    double d1 = -gamma * (M22 * e21 - T.m12 * e22) / det;
    double d2 = -gamma * (M11 * e22 - T.m12 * e21) / det;
    double F1 = c->z[0], F2 = c->z[1];
    c->z[0] = F1 + TC * d1;
    c->z[1] = F2 + TC * d2;
    *t1 += F1;
    *t2 += F2;
}

/* "computed-torque": kp = 100, kd = 20 */
HOT void ct(double y1, double y2, double y3, double y4, Ref r, Terms T, double *t1, double *t2) {
    double w1 = r.qddr - 20.0 * (y3 - r.qdr) - 100.0 * (y1 - r.qr);
    double w2 = r.qddr - 20.0 * (y4 - r.qdr) - 100.0 * (y2 - r.qr);
    *t1 = M11 * w1 + T.m12 * w2 + T.n1;
    *t2 = T.m12 * w1 + M22 * w2 + T.n2;
}

/* "sliding-mode": lambda = 10, k = (10, 5), phi = 0.5, boundary layer */
HOT void smc(double y1, double y2, double y3, double y4, Ref r, Terms T, double *t1, double *t2) {
    double ed1 = y3 - r.qdr, ed2 = y4 - r.qdr;
    double s1 = ed1 + 10.0 * (y1 - r.qr), s2 = ed2 + 10.0 * (y2 - r.qr);
    double k1 = 10.0 * unit_sat(s1 * (1.0 / 0.5)), k2 = 5.0 * unit_sat(s2 * (1.0 / 0.5));
    double w1 = r.qddr - 10.0 * ed1, w2 = r.qddr - 10.0 * ed2;
    *t1 = M11 * w1 + T.m12 * w2 + T.n1 - k1;
    *t2 = T.m12 * w1 + M22 * w2 + T.n2 - k2;
}

/* "backstepping-sliding-mode": gains (9, 9, 9, 9), k = (2, 1), phi = 0.5, observer gain L = 50,
 * F^(0) = 0. State: z1, z2, F^1, F^2 (of the previous sample), started. */
HOT void bsmc(CState *c, double y1, double y2, double y3, double y4, Ref r, Terms T, double *t1, double *t2) {
    const double L = 50.0;
    double e21, e22;
    bs_core(9.0, 9.0, 9.0, 9.0, y1, y2, y3, y4, r, T, &e21, &e22, t1, t2);
    double m1 = L * (M11 * y3 + T.m12 * y4), m2 = L * (T.m12 * y3 + M22 * y4);
    if (c->z[4] == 0.0) {
        c->z[0] = 0.0 + m1;
        c->z[1] = 0.0 + m2;
        c->z[4] = 1.0;
    }
    double F1 = c->z[0] - m1, F2 = c->z[1] - m2;
    *t1 = *t1 + F1 - 2.0 * unit_sat(e21 * (1.0 / 0.5));
    *t2 = *t2 + F2 - 1.0 * unit_sat(e22 * (1.0 / 0.5));
    double u1 = clip(*t1), u2 = clip(*t2);
    double md = -T.h * (y3 - y4); /* M^_dot = [[0, md], [md, 0]] */
    c->z[0] += TC * L * (u1 - T.n1 + md * y4 - F1);
    c->z[1] += TC * L * (u2 - T.n2 + md * y3 - F2);
    c->z[2] = F1;
    c->z[3] = F2;
}

/* "pid": kp = (358, 76.1), ki = (1790, 380), kd = (23.9, 5.07), derivative cut-off 50 Hz, gravity
 * compensated; a_d = 1 - exp(-2 pi 50 T) is computed once by the caller. State: I1, I2, D1, D2. */
HOT double pid_joint(double kp, double ki, double kd, double a, double e, double ed, double *I, double *D, double g) {
    *D = *D + a * (ed - *D);
    double tau = kp * e + ki * *I + kd * *D + g;
    if (!(fabs(tau) >= LIM && tau * e > 0.0)) *I = *I + TC * e;
    return tau;
}

HOT void pid(CState *c, double a_d, double y1, double y2, double y3, double y4, Ref r, const Terms *T0, int noisy,
             double *t1, double *t2) {
    /* G^(y): with perfect sensors the plant's sines at x */
    double s1 = noisy ? sin(y1) : T0->s1, s2 = noisy ? sin(y2) : T0->s2;
    double g1 = -(G1 * s1), g2 = -(G2 * s2);
    *t1 = pid_joint(358.0, 1790.0, 23.9, a_d, r.qr - y1, r.qdr - y3, &c->z[0], &c->z[2], g1);
    *t2 = pid_joint(76.1, 380.0, 5.07, a_d, r.qr - y2, r.qdr - y4, &c->z[1], &c->z[3], g2);
}

/* "impedance-fsm": the Open Source Leg's knee impedance per phase and kneelab's default transitions.
 * State: phase, phase_start. tau1 = 0. */
#define DEG (3.141592653589793 / 180.0)
static const double IMP_K[4] = {99.372, 99.372, 39.749, 15.899};
static const double IMP_B[4] = {3.180, 1.272, 0.063, 3.816};
static const double IMP_EQ[4] = {5.0 * DEG, 8.0 * DEG, 60.0 * DEG, 5.0 * DEG};

HOT int next_phase(int k, double knee, double knee_rate, double shank, double thigh_rate) {
    int loaded = thigh_rate < -0.5;
    if (k == 0) {
        if (shank < -(6.0 * DEG) && loaded) return 1;
    } else if (k == 1) {
        if (thigh_rate > 1.0) return 2;
    } else if (k == 2) {
        if (knee > 50.0 * DEG && knee_rate < 3.0 * DEG) return 3;
    } else if (knee < 30.0 * DEG || loaded) {
        return 0;
    }
    return k;
}

HOT void imp(CState *c, double t, double y1, double y2, double y3, double y4, double *t1, double *t2) {
    int k = (int)c->z[0];
    k = k < 0 ? 0 : (k > 3 ? 3 : k);
    double knee = y1 - y2, knee_rate = y3 - y4;
    if (t - c->z[1] >= 0.05) {
        int n = next_phase(k, knee, knee_rate, y2, y3);
        if (n != k) {
            k = n;
            c->z[1] = t;
        }
    }
    c->z[0] = (double)k;
    *t1 = 0.0;
    *t2 = -(IMP_K[k] * (IMP_EQ[k] - knee) - IMP_B[k] * knee_rate);
}

/* The paper's per-link form (bs_core with per_link, kneelab.controllers.backstepping): each link
 * uses its own diagonal inertia, tau_i = M^_ii v_i + n^_i + M^_ij qdd_j, the last term left to the
 * loop solver (the acceleration gains b12 = b21 = M^12). g: c1, c2, c3, c4, then ABC's gamma1,
 * gamma2 (the paper's law, sign corrected: dF^/dt = -gamma e2; F^(0) = 0). */
HOT void bs_per_link(const double *g, double y1, double y2, double y3, double y4, Ref r, Terms T, double *e21,
                     double *e22, double *t1, double *t2) {
    double c1 = g[0], c2 = g[1], c3 = g[2], c4 = g[3];
    double e11 = y1 - r.qr, e12 = y2 - r.qr, ed1 = y3 - r.qdr, ed2 = y4 - r.qdr;
    *e21 = ed1 + c1 * e11;
    *e22 = ed2 + c3 * e12;
    double w1 = r.qddr - c1 * ed1 - e11 - c2 * *e21;
    double w2 = r.qddr - c3 * ed2 - e12 - c4 * *e22;
    *t1 = M11 * w1 + T.n1;
    *t2 = M22 * w2 + T.n2;
}

HOT void abc_per_link(CState *c, const double *g, double y1, double y2, double y3, double y4, Ref r, Terms T,
                      double *t1, double *t2) {
    double e21, e22;
    bs_per_link(g, y1, y2, y3, y4, r, T, &e21, &e22, t1, t2);
    double d1 = -g[4] * e21, d2 = -g[5] * e22;
    double F1 = c->z[0], F2 = c->z[1];
    c->z[0] = F1 + TC * d1;
    c->z[1] = F2 + TC * d2;
    *t1 += F1;
    *t2 += F2;
}

/* kneelab.engine._core.resolve: u = sat(tau0 + B qdd) with qdd the plant's acceleration at x_k
 * (T: the plant's M12 and n there, shared with the first RK4 stage), B = [[0, B12], [B21, 0]],
 * F the load; the first of the nine cases (joint free, or clamped at +-LIM) that is consistent. */
static const double SAT_S1[9] = {0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 1.0, -1.0, -1.0};
static const double SAT_S2[9] = {0.0, 0.0, 0.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0};

HOT void resolve(Terms T, double f1, double f2, double t1, double t2, double B12, double B21, double *o1,
                 double *o2) {
    const double M12 = T.m12;
    const double det = M11 * M22 - M12 * M12;
    const double W11 = -B12 * M12 / det, W12 = B12 * M11 / det;
    const double W21 = B21 * M22 / det, W22 = -B21 * M12 / det;
    const double b1 = T.n1 + f1, b2 = T.n2 + f2;
    const double c1 = t1 - (W11 * b1 + W12 * b2), c2 = t2 - (W21 * b1 + W22 * b2);
    const double A11 = 1.0 - W11, A22 = 1.0 - W22;
    for (int i = 0; i < 9; i++) {
        const double s1 = SAT_S1[i], s2 = SAT_S2[i];
        double u1, u2;
        if (s1 == 0.0 && s2 == 0.0) {
            const double dA = A11 * A22 - W12 * W21;
            u1 = (A22 * c1 + W12 * c2) / dA;
            u2 = (A11 * c2 + W21 * c1) / dA;
        } else if (s1 == 0.0) {
            u2 = s2 * LIM;
            u1 = (c1 + W12 * u2) / A11;
        } else if (s2 == 0.0) {
            u1 = s1 * LIM;
            u2 = (c2 + W21 * u1) / A22;
        } else {
            u1 = s1 * LIM;
            u2 = s2 * LIM;
        }
        const double g1 = c1 + W11 * u1 + W12 * u2, g2 = c2 + W21 * u1 + W22 * u2;
        const int ok1 = s1 == 0.0 ? fabs(u1) <= LIM : s1 * g1 >= LIM;
        const int ok2 = s2 == 0.0 ? fabs(u2) <= LIM : s2 * g2 >= LIM;
        if (ok1 && ok2) {
            *o1 = u1;
            *o2 = u2;
            return;
        }
    }
    const double dA = A11 * A22 - W12 * W21;
    *o1 = clip((A22 * c1 + W12 * c2) / dA);
    *o2 = clip((A11 * c2 + W21 * c1) / dA);
}

HOT long run_core(const double *x0, double F1, double F2, long N, double *acc, double *out_x, int log,
                  double *t_log, double *x_log, double *r_log, double *u_log, double *f_log, double *y_log,
                  const int ctrl, const int noisy, Rng g, double sigma, double a_f, const double *gains) {
    const double h = 0.5 * DT, h6 = DT / 6.0, lim_s = LIM * (1.0 - 1e-12), inv_tc = 1.0 / TC;
    double x1 = x0[0], x2 = x0[1], v1 = x0[2], v2 = x0[3];
    double u1 = 0.0, u2 = 0.0;
    double se1 = 0.0, se2 = 0.0, me1 = 0.0, me2 = 0.0, st1 = 0.0, st2 = 0.0;
    double sr1 = 0.0, sr2 = 0.0, nr = 0.0, sat1 = 0.0, sat2 = 0.0;
    double sk = 0.0; /* the knee angle's squared error, (e1 - e2)^2, as kneelab sums it */
    long fail = -1, k;
    /* the controller's initial state: zeros for all of them (PID's integrals and filters, the
     * estimates F^ = 0, the impedance's early stance at t = 0) */
    CState cs = {{0.0, 0.0, 0.0, 0.0, 0.0}};
    const double a_d = 1.0 - exp(-2.0 * 3.141592653589793 * 50.0 * TC); /* PID's derivative filter */
    /* the noisy sensors' state (kneelab's Sensors.initial_state): last measured position, filtered
     * velocity (the true initial one), started */
    double sp1 = x1, sp2 = x2, sv1 = v1, sv2 = v2;
    int started = 0;
    double ylog1 = x1, ylog2 = x2, ylog3 = v1, ylog4 = v2; /* y of the last control sample */
    for (k = 0; k <= N; k++) {
        const double t = k * DT;
        /* reference: one sincos of t serves both links */
        const double s = sin(OMEGA * t), c = cos(OMEGA * t);
        const double qr = AMP * s, qdr = AMP * OMEGA * c, qddr = -AMP * OMEGA * OMEGA * s;
        const Ref r = {qr, qdr, qddr};
        /* M(q), C qd + G at x_k: the controller's model and the first RK4 stage */
        const Terms T0 = terms(x1, x2, v1, v2);
        if (k % NSUB == 0) {
            double y1 = x1, y2 = x2, y3 = v1, y4 = v2;
            if (noisy) { /* kneelab's sensor_kernel: position noise, differentiated velocity */
                y1 = x1 + sigma * standard_normal(g);
                y2 = x2 + sigma * standard_normal(g);
                if (started) {
                    sv1 += a_f * ((y1 - sp1) / TC - sv1);
                    sv2 += a_f * ((y2 - sp2) / TC - sv2);
                }
                started = 1;
                sp1 = y1;
                sp2 = y2;
                y3 = sv1;
                y4 = sv2;
            }
            ylog1 = y1; ylog2 = y2; ylog3 = y3; ylog4 = y4;
            double c1t, c2t, e21, e22;
            switch (ctrl) { /* a constant in each entry point: the switch folds away */
            case BC:
                bs_core(9.0, 9.0, 9.0, 9.0, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &e21, &e22, &c1t,
                        &c2t);
                break;
            case ABC:
                abc(&cs, 50.0, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            case ABC10:
                abc(&cs, 10.0, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            case CT:
                ct(y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            case SMC:
                smc(y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            case BSMC:
                bsmc(&cs, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            case PID:
                pid(&cs, a_d, y1, y2, y3, y4, r, &T0, noisy, &c1t, &c2t);
                break;
            case BCPL:
                bs_per_link(gains, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &e21, &e22, &c1t, &c2t);
                break;
            case ABCPL:
                abc_per_link(&cs, gains, y1, y2, y3, y4, r, model_at(y1, y2, y3, y4, &T0, noisy), &c1t, &c2t);
                break;
            default:
                imp(&cs, t, y1, y2, y3, y4, &c1t, &c2t);
            }
            double n1, n2;
            if (ctrl == BCPL || ctrl == ABCPL) { /* b12 = b21 = M^12 at y; the plant at x_k: T0 */
                const double b = model_at(y1, y2, y3, y4, &T0, noisy).m12;
                resolve(T0, F1, F2, c1t, c2t, b, b, &n1, &n2);
            } else {
                n1 = clip(c1t);
                n2 = clip(c2t);
            }
            if (k > 0) {
                double d1 = (n1 - u1) * inv_tc, d2 = (n2 - u2) * inv_tc;
                sr1 += d1 * d1;
                sr2 += d2 * d2;
                nr += 1.0;
            }
            u1 = n1;
            u2 = n2;
        }
        const double p1 = u1 - F1, p2 = u2 - F2; /* net torque, held over the step */
        double a1, a2;
        solve(T0, p1, p2, &a1, &a2);
        {
            double e1 = x1 - qr, e2 = x2 - qr;
            se1 += e1 * e1;
            se2 += e2 * e2;
            sk += (e1 - e2) * (e1 - e2);
            const double a1e = fabs(e1), a2e = fabs(e2);
            me1 = a1e > me1 ? a1e : me1; /* as Python's max(me, |e|); fmax would be a libm call */
            me2 = a2e > me2 ? a2e : me2;
            st1 += u1 * u1;
            st2 += u2 * u2;
            sat1 += fabs(u1) >= lim_s;
            sat2 += fabs(u2) >= lim_s;
        }
        if (log) {
            t_log[k] = t;
            x_log[4 * k] = x1; x_log[4 * k + 1] = x2; x_log[4 * k + 2] = v1; x_log[4 * k + 3] = v2;
            r_log[4 * k] = qr; r_log[4 * k + 1] = qr; r_log[4 * k + 2] = qdr; r_log[4 * k + 3] = qdr;
            u_log[2 * k] = u1; u_log[2 * k + 1] = u2;
            f_log[2 * k] = F1; f_log[2 * k + 1] = F2;
            y_log[4 * k] = ylog1; y_log[4 * k + 1] = ylog2; y_log[4 * k + 2] = ylog3; y_log[4 * k + 3] = ylog4;
        }
        if (k == N) break;
        /* RK4 */
        double w1b = v1 + h * a1, w2b = v2 + h * a2, b1, b2;
        accel(x1 + h * v1, x2 + h * v2, w1b, w2b, p1, p2, &b1, &b2);
        double w1c = v1 + h * b1, w2c = v2 + h * b2, c1, c2;
        accel(x1 + h * w1b, x2 + h * w2b, w1c, w2c, p1, p2, &c1, &c2);
        double w1d = v1 + DT * c1, w2d = v2 + DT * c2, d1, d2;
        accel(x1 + DT * w1c, x2 + DT * w2c, w1d, w2d, p1, p2, &d1, &d2);
        double nx1 = x1 + h6 * (v1 + 2.0 * w1b + 2.0 * w1c + w1d);
        double nx2 = x2 + h6 * (v2 + 2.0 * w2b + 2.0 * w2c + w2d);
        double nv1 = v1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1);
        double nv2 = v2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2);
        /* divergence: not finite or too fast */
        if (!isfinite(nx1) || !isfinite(nx2) || !isfinite(nv1) || !isfinite(nv2) || fabs(nv1) > VMAX ||
            fabs(nv2) > VMAX) {
            x1 = nx1; x2 = nx2; v1 = nv1; v2 = nv2;
            fail = k + 1;
            break;
        }
        x1 = nx1; x2 = nx2; v1 = nv1; v2 = nv2;
    }
    acc[0] = se1; acc[1] = se2; acc[2] = me1; acc[3] = me2; acc[4] = st1; acc[5] = st2;
    acc[6] = sr1; acc[7] = sr2; acc[8] = nr; acc[9] = sat1; acc[10] = sat2;
    acc[11] = (double)(fail < 0 ? N + 1 : fail);
    acc[12] = fail < 0 ? NAN : fail * DT;
    acc[13] = sk;
    out_x[0] = x1; out_x[1] = x2; out_x[2] = v1; out_x[3] = v2;
    return fail;
}

static const Rng NO_RNG = {0, 0, 0, 0};

/* Two entry points per controller: NAME_run (perfect sensors) and NAME_run_noisy (kneelab's noisy
 * sensors: position noise sigma on both joints, drawn from the stream st that the caller seeds as
 * kneelab seeds a run, and the differentiated velocity through the filter a_f = 1 - exp(-2 pi f_c T)),
 * both metrics only. */
#define ENTRIES(name, id, id_noisy)                                                                                   \
    long name##_run(const double *x0, double F1, double F2, long N, double *acc, double *out_x) {                      \
        return run_core(x0, F1, F2, N, acc, out_x, 0, 0, 0, 0, 0, 0, 0, id, 0, NO_RNG, 0.0, 0.0, 0);                     \
    }                                                                                                                  \
    long name##_run_noisy(const double *x0, double F1, double F2, long N, double *acc, double *out_x, uint64_t *st,    \
                          const uint64_t *ki, const double *wi, const double *fi, double sigma, double a_f) {          \
        Rng g = {st, ki, wi, fi};                                                                                      \
        return run_core(x0, F1, F2, N, acc, out_x, 0, 0, 0, 0, 0, 0, 0, id_noisy, 1, g, sigma, a_f, 0);                  \
    }

ENTRIES(bc, BC, BC)
ENTRIES(abc, ABC, ABC10) /* gamma = 10 with noise (the benchmark's NOISY_KEYS) */
ENTRIES(ct, CT, CT)
ENTRIES(smc, SMC, SMC)
ENTRIES(bsmc, BSMC, BSMC)
ENTRIES(pid, PID, PID)
ENTRIES(imp, IMP, IMP)

/* BC, metrics and every sample logged: t (N+1), x (N+1, 4), r (N+1, 4), tau (N+1, 2), F (N+1, 2),
 * measured y (N+1, 4) */
long bc_run_log(const double *x0, double F1, double F2, long N, double *acc, double *out_x, double *t_log,
                double *x_log, double *r_log, double *u_log, double *f_log, double *y_log) {
    return run_core(x0, F1, F2, N, acc, out_x, 1, t_log, x_log, r_log, u_log, f_log, y_log, BC, 0, NO_RNG, 0.0, 0.0,
                    0);
}

/* The per-link twins: the paper's gains (BC: Table II's 9, 9, 9, 9; ABC: 11, 12, 15, 20 with
 * kneelab.scenarios.PAPER_GAMMA and the law "paper"), and the same loop with the gains given. */
static const double BCPL_GAINS[6] = {9.0, 9.0, 9.0, 9.0, 0.0, 0.0};
static const double ABCPL_GAINS[6] = {11.0, 12.0, 15.0, 20.0, 765.1, 989.0};

#define PER_LINK_ENTRIES(name, id, gains)                                                                         \
    long name##_run(const double *x0, double F1, double F2, long N, double *acc, double *out_x) {                  \
        return run_core(x0, F1, F2, N, acc, out_x, 0, 0, 0, 0, 0, 0, 0, id, 0, NO_RNG, 0.0, 0.0, gains);           \
    }                                                                                                              \
    /* g (6): c1, c2, c3, c4, gamma1, gamma2 (BC reads the first four) */                                           \
    long name##_run_gains(const double *x0, double F1, double F2, long N, double *acc, double *out_x,             \
                          const double *g) {                                                                       \
        return run_core(x0, F1, F2, N, acc, out_x, 0, 0, 0, 0, 0, 0, 0, id, 0, NO_RNG, 0.0, 0.0, g);               \
    }                                                                                                              \
    long name##_run_log(const double *x0, double F1, double F2, long N, double *acc, double *out_x, double *t_log, \
                        double *x_log, double *r_log, double *u_log, double *f_log, double *y_log) {               \
        return run_core(x0, F1, F2, N, acc, out_x, 1, t_log, x_log, r_log, u_log, f_log, y_log, id, 0, NO_RNG,    \
                        0.0, 0.0, gains);                                                                          \
    }

PER_LINK_ENTRIES(bcpl, BCPL, BCPL_GAINS)
PER_LINK_ENTRIES(abcpl, ABCPL, ABCPL_GAINS)
