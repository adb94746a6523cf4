#include <math.h>
#include <stdio.h>
#include <string.h>
#include "rosenbrock.h"

/* RODAS4 coefficients in the form
 *   (I/(gamma h) - J) K_i = f(t + alpha_i h, x + sum_j a_ij K_j)
 *                           + sum_j (c_ij / h) K_j + h gamma_i df/dt,
 *   x_new = x + sum_j m_j K_j,   error estimate = K_6. */
#define STAGES 6
static const double GAMMA = 0.25;
static const double ALPHA[STAGES] = {0.0, 0.386, 0.210, 0.630, 1.0, 1.0};
static const double GAMMA_I[STAGES] = {0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0};
static const double A[STAGES][STAGES] = {
    {0},
    {1.544},
    {0.9466785280815826, 0.2557011698983284},
    {3.314825187068521, 2.896124015972201, 0.9986419139977817},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0},
};
static const double C[STAGES][STAGES] = {
    {0},
    {-5.6688},
    {-2.430093356833875, -0.2063599157091915},
    {-0.1073529058151375, -9.594562251023355, -20.47028614809616},
    {7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160},
    {8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054},
};
static const double M[STAGES] = {1.221224509226641, 6.019134481288629, 12.53708332932087,
                                 -0.6878860361058950, 1.0, 1.0};

#define MAX_STEPS_PER_CALL 10000000L

/* LU decomposition with partial pivoting of the n x n row-major matrix a. */
static int lu_decompose(int n, double *a, int *piv) {
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; i++) {
            if (fabs(a[i * n + k]) > best) { best = fabs(a[i * n + k]); p = i; }
        }
        if (!(best > 0) || !isfinite(best)) return -1;
        piv[k] = p;
        if (p != k) {
            for (int j = 0; j < n; j++) {
                double tmp = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = tmp;
            }
        }
        for (int i = k + 1; i < n; i++) {
            double f = a[i * n + k] / a[k * n + k];
            a[i * n + k] = f;
            for (int j = k + 1; j < n; j++) a[i * n + j] -= f * a[k * n + j];
        }
    }
    return 0;
}

static void lu_solve(int n, const double *lu, const int *piv, double *b) {
    /* whole rows (multipliers included) were swapped: apply every swap first */
    for (int k = 0; k < n; k++)
        if (piv[k] != k) { double tmp = b[k]; b[k] = b[piv[k]]; b[piv[k]] = tmp; }
    for (int k = 0; k < n; k++)
        for (int i = k + 1; i < n; i++) b[i] -= lu[i * n + k] * b[k];
    for (int i = n - 1; i >= 0; i--) {
        for (int j = i + 1; j < n; j++) b[i] -= lu[i * n + j] * b[j];
        b[i] /= lu[i * n + i];
    }
}

/* Initial step size: one explicit-Euler-sized guess from |x| and |f| (Hairer's rule, simplified). */
static double initial_step(const RosProblem *p, double t, const double *x, double span) {
    double dx[ROS_MAX_DIM], d0 = 0, d1 = 0;
    p->rhs(p->ctx, t, x, dx);
    for (int i = 0; i < p->n; i++) {
        double sc = p->atol + p->rtol * fabs(x[i]);
        d0 += (x[i] / sc) * (x[i] / sc);
        d1 += (dx[i] / sc) * (dx[i] / sc);
    }
    d0 = sqrt(d0 / p->n);
    d1 = sqrt(d1 / p->n);
    double h = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    h = fmin(h, span);
    return fmax(h, 1e-12 * fmax(1.0, fabs(t)));
}

int rodas4_integrate(const RosProblem *p, double *t_io, double t_end, double *x,
                     RosMemory *mem, char *msg, size_t msg_len) {
    const int n = p->n;
    double t = *t_io;
    if (n < 1 || n > ROS_MAX_DIM) {
        snprintf(msg, msg_len, "integrator dimension %d out of range", n);
        return -1;
    }
    if (!(t_end > t)) return 0;
    double h = mem->h_next > 0 ? mem->h_next : initial_step(p, t, x, t_end - t);
    double f0[ROS_MAX_DIM], dfdt[ROS_MAX_DIM], jac[ROS_MAX_DIM * ROS_MAX_DIM];
    double lu[ROS_MAX_DIM * ROS_MAX_DIM], k[STAGES][ROS_MAX_DIM];
    double y[ROS_MAX_DIM], xnew[ROS_MAX_DIM];
    int piv[ROS_MAX_DIM];
    int have_jacobian = 0;
    int rejected_last = 0;

    for (long steps = 0; t < t_end; steps++) {
        if (steps >= MAX_STEPS_PER_CALL) {
            snprintf(msg, msg_len, "integrator exceeded %ld steps at t = %.17g", MAX_STEPS_PER_CALL, t);
            *t_io = t;
            return -1;
        }
        /* land exactly on t_end; stretch by up to 1 % instead of leaving a sliver */
        int last = 0;
        double h_try = h;
        if (t + 1.01 * h >= t_end) { h_try = t_end - t; last = 1; }
        /* a communication step shorter than this is still taken (as one step) */
        if (!last && h_try < 1e-14 * fmax(1.0, fabs(t))) {
            snprintf(msg, msg_len, "integrator step size underflow (h = %g) at t = %.17g", h_try, t);
            *t_io = t;
            return -1;
        }
        if (!have_jacobian) {
            p->rhs(p->ctx, t, x, f0);
            p->jacobian(p->ctx, t, x, jac, dfdt);
            have_jacobian = 1;
        }
        for (int i = 0; i < n * n; i++) lu[i] = -jac[i];
        for (int i = 0; i < n; i++) lu[i * n + i] += 1.0 / (GAMMA * h_try);
        double err = INFINITY;
        if (lu_decompose(n, lu, piv) == 0) {
            for (int s = 0; s < STAGES; s++) {
                double *ks = k[s];
                if (s == 0) {
                    memcpy(ks, f0, sizeof(double) * n);
                } else {
                    for (int i = 0; i < n; i++) {
                        y[i] = x[i];
                        for (int j = 0; j < s; j++) y[i] += A[s][j] * k[j][i];
                    }
                    p->rhs(p->ctx, t + ALPHA[s] * h_try, y, ks);
                    for (int i = 0; i < n; i++)
                        for (int j = 0; j < s; j++) ks[i] += C[s][j] / h_try * k[j][i];
                }
                for (int i = 0; i < n; i++) ks[i] += h_try * GAMMA_I[s] * dfdt[i];
                lu_solve(n, lu, piv, ks);
            }
            /* Error estimate K_6, filtered through (I - gamma h J)^-1 (Shampine's
             * device, as in RADAU5): stiff components of the estimate are damped
             * like the method damps them, so a fast transient the L-stable method
             * already suppresses (e.g. after an input kink at a communication
             * point, with feedback eigenvalues near -1e6) does not force
             * microsecond steps. */
            double est[ROS_MAX_DIM];
            for (int i = 0; i < n; i++) est[i] = k[STAGES - 1][i] / (GAMMA * h_try);
            lu_solve(n, lu, piv, est);
            double sum = 0;
            for (int i = 0; i < n; i++) {
                xnew[i] = x[i];
                for (int s = 0; s < STAGES; s++) xnew[i] += M[s] * k[s][i];
                double sc = p->atol + p->rtol * fmax(fabs(x[i]), fabs(xnew[i]));
                double e = est[i] / sc;
                sum += e * e;
            }
            err = sqrt(sum / n);
        }
        if (!isfinite(err)) err = 1e10;
        double fac = 0.9 * pow(fmax(err, 1e-10), -0.25);
        fac = fmin(6.0, fmax(0.2, fac));
        if (err <= 1.0) {
            t = last ? t_end : t + h_try;
            memcpy(x, xnew, sizeof(double) * n);
            mem->accepted++;
            have_jacobian = 0;
            if (rejected_last) fac = fmin(fac, 1.0);
            double h_new = h_try * fac;
            /* a step cut short to land on t_end says little about the next one */
            h = last ? fmax(h_new, h) : h_new;
            rejected_last = 0;
        } else {
            mem->rejected++;
            h = h_try * fac;
            rejected_last = 1;
        }
    }
    mem->h_next = h;
    *t_io = t;
    return 0;
}
