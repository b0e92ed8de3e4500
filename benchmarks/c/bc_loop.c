/* The baseline for benchmarks/bench_engine.py: the same 10 s, 1 kHz Backstepping run as
 * kneelab's compiled engine (vector form, sine reference, constant load, RK4 at 1 ms, torque
 * saturation, every sample logged), written in plain C. Build: gcc -O2 bc_loop.c -lm.
 * Usage: bc_loop REPEATS -> prints the best wall time per run [s] and the final state. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static const double m1 = 5.28, m2 = 2.23, I1 = 0.033, I2 = 0.033, L1 = 0.302, r1 = 0.236, r2 = 0.189, g = 9.81;

static void terms(double q1, double q2, double v1, double v2, double *M11, double *M12, double *M22, double *n1, double *n2) {
    double d = q1 - q2, k = m2 * L1 * r2;
    *M11 = I1 + m1 * r1 * r1 + m2 * L1 * L1;
    *M22 = I2 + m2 * r2 * r2;
    *M12 = k * cos(d);
    double h = k * sin(d);
    *n1 = h * v2 * v2 - (m1 * r1 + m2 * L1) * g * sin(q1);
    *n2 = -h * v1 * v1 - m2 * r2 * g * sin(q2);
}

static void accel(double q1, double q2, double v1, double v2, double u1, double u2, double *a1, double *a2) {
    double M11, M12, M22, n1, n2;
    terms(q1, q2, v1, v2, &M11, &M12, &M22, &n1, &n2);
    double b1 = u1 - n1, b2 = u2 - n2, det = M11 * M22 - M12 * M12;
    *a1 = (M22 * b1 - M12 * b2) / det;
    *a2 = (M11 * b2 - M12 * b1) / det;
}

static double clip(double v, double lim) { return v > lim ? lim : (v < -lim ? -lim : v); }

static double run(double *t_log, double *x_log, double *r_log, double *u_log, double *f_log, double *out) {
    const int N = 10000;
    const double dt = 1e-3, h = 0.5 * dt, lim = 100.0, A = 0.5, w = 1.0, F1 = 1.212, F2 = 0.5843, c = 9.0;
    double x1 = 0, x2 = 0, v1 = A * w, v2 = A * w, u1 = 0, u2 = 0, se = 0;
    for (int k = 0; k <= N; k++) {
        double t = k * dt, s = sin(w * t), co = cos(w * t);
        double qd = A * s, qdd = A * w * co, qddd = -A * w * w * s;
        double e11 = x1 - qd, e12 = x2 - qd, ed1 = v1 - qdd, ed2 = v2 - qdd;
        double e21 = ed1 + c * e11, e22 = ed2 + c * e12;
        double w1 = qddd - c * ed1 - e11 - c * e21, w2 = qddd - c * ed2 - e12 - c * e22;
        double M11, M12, M22, n1, n2;
        terms(x1, x2, v1, v2, &M11, &M12, &M22, &n1, &n2);
        u1 = clip(M11 * w1 + M12 * w2 + n1, lim);
        u2 = clip(M12 * w1 + M22 * w2 + n2, lim);
        se += e11 * e11;
        t_log[k] = t;
        x_log[4 * k] = x1; x_log[4 * k + 1] = x2; x_log[4 * k + 2] = v1; x_log[4 * k + 3] = v2;
        r_log[4 * k] = qd; r_log[4 * k + 1] = qd; r_log[4 * k + 2] = qdd; r_log[4 * k + 3] = qdd;
        u_log[2 * k] = u1; u_log[2 * k + 1] = u2;
        f_log[2 * k] = F1; f_log[2 * k + 1] = F2;
        if (k == N) break;
        double a1, a2, b1, b2, c1, c2, d1, d2;
        accel(x1, x2, v1, v2, u1 - F1, u2 - F2, &a1, &a2);
        accel(x1 + h * v1, x2 + h * v2, v1 + h * a1, v2 + h * a2, u1 - F1, u2 - F2, &b1, &b2);
        accel(x1 + h * (v1 + h * a1), x2 + h * (v2 + h * a2), v1 + h * b1, v2 + h * b2, u1 - F1, u2 - F2, &c1, &c2);
        accel(x1 + dt * (v1 + h * b1), x2 + dt * (v2 + h * b2), v1 + dt * c1, v2 + dt * c2, u1 - F1, u2 - F2, &d1, &d2);
        double nx1 = x1 + (dt / 6.0) * (v1 + 2.0 * (v1 + h * a1) + 2.0 * (v1 + h * b1) + (v1 + dt * c1));
        double nx2 = x2 + (dt / 6.0) * (v2 + 2.0 * (v2 + h * a2) + 2.0 * (v2 + h * b2) + (v2 + dt * c2));
        double nv1 = v1 + (dt / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1);
        double nv2 = v2 + (dt / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2);
        if (!isfinite(nx1) || !isfinite(nx2) || !isfinite(nv1) || !isfinite(nv2) || fabs(nv1) > 100 || fabs(nv2) > 100) break;
        x1 = nx1; x2 = nx2; v1 = nv1; v2 = nv2;
    }
    out[0] = x1; out[1] = x2; out[2] = v1; out[3] = v2;
    return se;
}

int main(int argc, char **argv) {
    int reps = argc > 1 ? atoi(argv[1]) : 200;
    const int R = 10001;
    double *t_log = malloc(R * sizeof(double)), *x_log = malloc(4 * R * sizeof(double)), *r_log = malloc(4 * R * sizeof(double));
    double *u_log = malloc(2 * R * sizeof(double)), *f_log = malloc(2 * R * sizeof(double));
    double out[4], best = 1e9, sink = 0;
    for (int i = 0; i < reps; i++) {
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        sink += run(t_log, x_log, r_log, u_log, f_log, out);
        clock_gettime(CLOCK_MONOTONIC, &b);
        double dtm = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
        if (dtm < best) best = dtm;
    }
    printf("%.9e %.17g %.17g %.17g %.17g %g\n", best, out[0], out[1], out[2], out[3], sink);
    return 0;
}
