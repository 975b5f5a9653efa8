/* Rodas3 Rosenbrock solver of the Co-Simulation interface (see cs_solver.h).
 *
 * One step from x with step h, J = df/dx(x), W = I / (gamma h) - J:
 *   W k1 = f(x)
 *   W k2 = f(x) + (4 / h) k1
 *   W k3 = f(x + 2 k1) + (k1 - k2) / h
 *   W k4 = f(x + 2 k1 + k3) + (k1 - k2 - 8/3 k3) / h
 *   x_new = x + 2 k1 + k3 + k4,   error estimate k4,   gamma = 1/2.
 * Order 3, L-stable and stiffly accurate; the error estimate is the
 * difference to the embedded order-2 solution.  One-step: nothing is carried
 * across a communication point but the step size, so input jumps at the
 * communication points need no restart logic.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cs_solver.h"

#define GAMMA 0.5
#define MAX_STEPS_PER_CALL 1000000L

static int lu_factor(double* a, int* piv, int n) {
    for (int j = 0; j < n; j++) {
        int p = j;
        double amax = fabs(a[j + j * n]);
        for (int i = j + 1; i < n; i++) {
            double v = fabs(a[i + j * n]);
            if (v > amax) {
                amax = v;
                p = i;
            }
        }
        piv[j] = p;
        if (!(amax > 0.0) || !isfinite(amax)) return -1;
        if (p != j) {
            for (int c = 0; c < n; c++) {
                double tmp = a[j + c * n];
                a[j + c * n] = a[p + c * n];
                a[p + c * n] = tmp;
            }
        }
        double d = a[j + j * n];
        for (int i = j + 1; i < n; i++) a[i + j * n] /= d;
        for (int c = j + 1; c < n; c++) {
            double ajc = a[j + c * n];
            if (ajc != 0.0)
                for (int i = j + 1; i < n; i++) a[i + c * n] -= a[i + j * n] * ajc;
        }
    }
    return 0;
}

static void lu_solve(const double* a, const int* piv, int n, double* b) {
    for (int j = 0; j < n; j++) {
        int p = piv[j];
        if (p != j) {
            double tmp = b[j];
            b[j] = b[p];
            b[p] = tmp;
        }
    }
    for (int j = 0; j < n; j++) {
        double bj = b[j];
        if (bj != 0.0)
            for (int i = j + 1; i < n; i++) b[i] -= a[i + j * n] * bj;
    }
    for (int j = n - 1; j >= 0; j--) {
        b[j] /= a[j + j * n];
        double bj = b[j];
        if (bj != 0.0)
            for (int i = 0; i < j; i++) b[i] -= a[i + j * n] * bj;
    }
}

/* One Rodas3 step; f0 and jac hold f(x) and df/dx(x). 0: ok, -1: singular, -2: model failed or non-finite. */
static int rodas3_step(cs_solver* s, void* ctx, cs_rhs_fn rhs, const double* x, double h, int n) {
    const double g = 1.0 / (GAMMA * h);
    double *k1 = s->k[0], *k2 = s->k[1], *k3 = s->k[2], *k4 = s->k[3];
    for (int i = 0; i < n * n; i++) s->lu[i] = -s->jac[i];
    for (int i = 0; i < n; i++) s->lu[i + i * n] += g;
    if (lu_factor(s->lu, s->piv, n)) return -1;
    for (int i = 0; i < n; i++) k1[i] = s->f0[i];
    lu_solve(s->lu, s->piv, n, k1);
    for (int i = 0; i < n; i++) k2[i] = s->f0[i] + 4.0 / h * k1[i];
    lu_solve(s->lu, s->piv, n, k2);
    for (int i = 0; i < n; i++) s->ytmp[i] = x[i] + 2.0 * k1[i];
    if (rhs(ctx, s->ytmp, s->ftmp)) return -2;
    for (int i = 0; i < n; i++) k3[i] = s->ftmp[i] + (k1[i] - k2[i]) / h;
    lu_solve(s->lu, s->piv, n, k3);
    for (int i = 0; i < n; i++) s->ytmp[i] = x[i] + 2.0 * k1[i] + k3[i];
    if (rhs(ctx, s->ytmp, s->ftmp)) return -2;
    for (int i = 0; i < n; i++) k4[i] = s->ftmp[i] + (k1[i] - k2[i] - 8.0 / 3.0 * k3[i]) / h;
    lu_solve(s->lu, s->piv, n, k4);
    for (int i = 0; i < n; i++) {
        s->ynew[i] = x[i] + 2.0 * k1[i] + k3[i] + k4[i];
        if (!isfinite(s->ynew[i])) return -2;
    }
    return 0;
}

/* Weighted RMS norm of the error estimate k4 (weights as CVODE's with atol = rtol x nominal). */
static double error_norm(const cs_solver* s, const double* x, const double* nominal, double rtol, int n) {
    double sum = 0.0;
    for (int i = 0; i < n; i++) {
        double scale = rtol * (nominal[i] + fmax(fabs(x[i]), fabs(s->ynew[i])));
        double e = s->k[3][i] / scale;
        sum += e * e;
    }
    return sqrt(sum / n);
}

static int evaluate(cs_solver* s, void* ctx, cs_rhs_fn rhs, cs_jac_fn jac, const double* x, double t) {
    if (rhs(ctx, x, s->f0) || jac(ctx, x, s->jac)) {
        snprintf(s->message, sizeof s->message, "the model equations failed at t = %.9g s", t);
        return -1;
    }
    s->jacobians++;
    return 0;
}

static int fixed_steps(cs_solver* s, void* ctx, cs_rhs_fn rhs, cs_jac_fn jac, double* x, double t, double H,
                       double h_fixed) {
    const int n = NX;
    long m = (long)ceil(H / h_fixed - 1e-9);
    if (m < 1) m = 1;
    const double h = H / (double)m;
    for (long i = 0; i < m; i++) {
        double tc = t + (double)i * h;
        if (evaluate(s, ctx, rhs, jac, x, tc)) return -1;
        if (rodas3_step(s, ctx, rhs, x, h, n)) {
            snprintf(s->message, sizeof s->message, "fixed step %.3g s failed at t = %.9g s (singular iteration "
                     "matrix or non-finite state); use a smaller solver.fixed_step", h, tc);
            return -1;
        }
        memcpy(x, s->ynew, sizeof(double) * (size_t)n);
        s->steps++;
    }
    return 0;
}

int cs_integrate(cs_solver* s, void* ctx, cs_rhs_fn rhs, cs_jac_fn jac, double* x, const double* nominal,
                 double t, double H, double rtol, double h_max, double h_fixed, double* h_next) {
    const int n = NX;
    s->message[0] = '\0';
    if (n == 0 || !(H > 0.0)) return 0;
    if (h_fixed > 0.0) return fixed_steps(s, ctx, rhs, jac, x, t, H, h_fixed);
    if (!(rtol > 0.0)) {
        snprintf(s->message, sizeof s->message, "solver.rtol = %g must be > 0", rtol);
        return -1;
    }
    const double t_end = t + H;
    double h = *h_next > 0.0 ? *h_next : fmin(H, 1e-5);
    if (h_max > 0.0) h = fmin(h, h_max);
    double tc = t;
    int have_jac = 0, after_reject = 0;
    for (long count = 0; tc < t_end; count++) {
        if (count > MAX_STEPS_PER_CALL) {
            snprintf(s->message, sizeof s->message, "more than %ld steps between t = %.9g s and %.9g s", 
                     MAX_STEPS_PER_CALL, t, t_end);
            return -1;
        }
        const double rem = t_end - tc;
        double hs = h;
        int last = 0;
        if (hs * 1.05 >= rem) {
            hs = rem;
            last = 1;
        }
        if (!have_jac) {
            if (evaluate(s, ctx, rhs, jac, x, tc)) return -1;
            have_jac = 1;
        }
        int rc = rodas3_step(s, ctx, rhs, x, hs, n);
        double err = rc == 0 ? error_norm(s, x, nominal, rtol, n) : INFINITY;
        if (err <= 1.0) {
            memcpy(x, s->ynew, sizeof(double) * (size_t)n);
            tc = last ? t_end : tc + hs;
            have_jac = 0;
            s->steps++;
            double fac = fmin(5.0, fmax(0.2, 0.9 * pow(fmax(err, 1e-12), -1.0 / 3.0)));
            if (after_reject) fac = fmin(fac, 1.0);
            double proposal = hs * fac;
            h = (last && hs < h) ? fmax(h, proposal) : proposal;
            after_reject = 0;
        } else {
            s->rejected++;
            h = rc == 0 ? hs * fmax(0.2, 0.9 * pow(err, -1.0 / 3.0)) : 0.25 * hs;
            after_reject = 1;
            if (h < 1e-14 * fmax(1.0, fabs(tc))) {
                snprintf(s->message, sizeof s->message, "step size %.3g s too small at t = %.9g s (%s)", h, tc,
                         rc == -1 ? "singular iteration matrix" : rc == -2 ? "non-finite state"
                                                                            : "error test failed");
                return -1;
            }
        }
        if (h_max > 0.0) h = fmin(h, h_max);
    }
    *h_next = h;
    return 0;
}
