/* RODAS4: a stiffly accurate, L-stable Rosenbrock method of order 4 with an
 * embedded order-3 error estimate (Hairer & Wanner, Solving ODEs II, 2nd ed.,
 * section IV.7), with step-size control.  Small dense systems only. */
#ifndef ROSENBROCK_H
#define ROSENBROCK_H

#include <stddef.h>

#define ROS_MAX_DIM 8

typedef struct {
    int n;
    /* dx = f(t, x) */
    void (*rhs)(void *ctx, double t, const double *x, double *dx);
    /* dfdx (n x n, row-major) and the total time derivative dfdt at (t, x) */
    void (*jacobian)(void *ctx, double t, const double *x, double *dfdx, double *dfdt);
    void *ctx;
    double rtol, atol;
} RosProblem;

/* What the integrator carries from one call to the next (part of the FMU state). */
typedef struct {
    double h_next;     /* proposed next step size, 0 before the first step */
    long accepted;
    long rejected;
} RosMemory;

/* Integrate from *t to t_end exactly (the last step is cut to land on t_end).
 * On success returns 0, *t == t_end and x holds the solution.  On failure
 * returns -1 with *t and x at the last accepted point and a message in msg. */
int rodas4_integrate(const RosProblem *p, double *t, double t_end, double *x,
                     RosMemory *mem, char *msg, size_t msg_len);

#endif
