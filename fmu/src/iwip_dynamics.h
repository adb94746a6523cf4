/* Inertia wheel inverted pendulum dynamics, shared by every model that
 * contains the pendulum.  From the Lagrangian (eq. 14 of the source paper)
 *
 *   L = 1/2 I w1^2 + 1/2 i2 (w1 + w2)^2 - mgl cos(theta1),
 *   I = m1 l1^2 + m2 l2^2 + i1,  mgl = (m1 l1 + m2 l2) g,
 *
 * with generalised forces tau_pivot (theta1) and tau_motor (theta2):
 *
 *   (I + i2) a1 + i2 a2 - mgl sin(theta1) = tau_pivot
 *         i2 a1 + i2 a2                   = tau_motor
 *
 * solved:  a1 = (tau_pivot - tau_motor + mgl sin(theta1)) / I
 *          a2 = tau_motor / i2 - a1
 *             = (-i2 tau_pivot + (I + i2) tau_motor - i2 mgl sin(theta1)) / (I i2)
 * (the paper's eq. 15 misses the 1/I factor in its second line).
 */
#ifndef IWIP_DYNAMICS_H
#define IWIP_DYNAMICS_H

#include <math.h>
#include <stdio.h>
#include "model_variables.h"

typedef struct {
    double inertia;   /* I = m1 l1^2 + m2 l2^2 + i1 */
    double mgl;       /* (m1 l1 + m2 l2) g */
    double i2;        /* wheel inertia */
} IwipConstants;

static inline IwipConstants iwip_constants(const double *r) {
    IwipConstants c;
    c.inertia = r[VR_M1] * r[VR_L1] * r[VR_L1] + r[VR_M2] * r[VR_L2] * r[VR_L2] + r[VR_I1];
    c.mgl = (r[VR_M1] * r[VR_L1] + r[VR_M2] * r[VR_L2]) * r[VR_G];
    c.i2 = r[VR_I2];
    return c;
}

/* angular accelerations of the pendulum (a1) and of the wheel relative to it (a2) */
static inline void iwip_accelerations(const IwipConstants *c, double theta1, double tau_pivot,
                                      double tau_motor, double *a1, double *a2) {
    *a1 = (tau_pivot - tau_motor + c->mgl * sin(theta1)) / c->inertia;
    *a2 = tau_motor / c->i2 - *a1;
}

/* partials of a1, a2 with respect to (theta1, tau_pivot, tau_motor) */
static inline void iwip_acceleration_partials(const IwipConstants *c, double theta1,
                                              double da1[3], double da2[3]) {
    da1[0] = c->mgl * cos(theta1) / c->inertia;
    da1[1] = 1.0 / c->inertia;
    da1[2] = -1.0 / c->inertia;
    da2[0] = -da1[0];
    da2[1] = -da1[1];
    da2[2] = 1.0 / c->i2 + 1.0 / c->inertia;
}

/* Table 1 parameters and start values: finite, masses and inertias positive,
 * lengths and gravity non-negative, tolerance in its declared range. */
static inline const char *iwip_check_parameters(const double *r, char *buf, size_t len) {
    static const struct { int vr; const char *name; int rule; } checks[] = {
        /* rule: 1 = must be > 0, 2 = must be >= 0, 0 = finite only */
        {VR_M1, "m1", 1}, {VR_M2, "m2", 1}, {VR_I1, "i1", 1}, {VR_I2, "i2", 1},
        {VR_L1, "l1", 2}, {VR_L2, "l2", 2}, {VR_G, "g", 2},
        {VR_THETA1_START, "theta1_start", 0}, {VR_THETA2_START, "theta2_start", 0},
        {VR_OMEGA1_START, "omega1_start", 0}, {VR_OMEGA2_START, "omega2_start", 0},
    };
    for (size_t k = 0; k < sizeof checks / sizeof checks[0]; k++) {
        double v = r[checks[k].vr];
        if (!isfinite(v)) {
            snprintf(buf, len, "parameter %s = %g is not finite", checks[k].name, v);
            return buf;
        }
        if (checks[k].rule == 1 && !(v > 0)) {
            snprintf(buf, len, "parameter %s = %g must be positive", checks[k].name, v);
            return buf;
        }
        if (checks[k].rule == 2 && !(v >= 0)) {
            snprintf(buf, len, "parameter %s = %g must not be negative", checks[k].name, v);
            return buf;
        }
    }
    double tol = r[VR_REL_TOLERANCE];
    if (!(tol >= 1e-14 && tol <= 1e-2)) {
        snprintf(buf, len, "parameter rel_tolerance = %g is outside [1e-14, 1e-2]", tol);
        return buf;
    }
    return NULL;
}

#endif
