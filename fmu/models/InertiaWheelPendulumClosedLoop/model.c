/* Closed-loop physics: the pendulum with, per joint j,
 *   tau_j = u_ff_j + exp(gain_rate t) sum_k (Kp_jk (thetak_ref - thetak) + Kd_jk (omegak_ref - omegak)),
 * the diagonal gains named Kp1, Kp2, Kd1, Kd2 and the cross-coupling ones Kp12,
 * Kp21, Kd12, Kd21.  The feedback is integrated with the plant (Kd = 400 puts an
 * eigenvalue near -9.8e5 1/s, far too stiff for feedback sampled at
 * communication points). */
#include <string.h>
#include "config.h"
#include "model.h"
#include "iwip_dynamics.h"

const char *model_check_parameters(const double *r, char *buf, size_t len) {
    const char *msg = iwip_check_parameters(r, buf, len);
    if (msg) return msg;
    static const struct { int vr; const char *name; } gains[] = {
        {VR_KP1, "Kp1"}, {VR_KP2, "Kp2"}, {VR_KD1, "Kd1"}, {VR_KD2, "Kd2"},
        {VR_KP12, "Kp12"}, {VR_KP21, "Kp21"}, {VR_KD12, "Kd12"}, {VR_KD21, "Kd21"},
        {VR_GAIN_RATE, "gain_rate"}};
    for (size_t k = 0; k < sizeof gains / sizeof gains[0]; k++) {
        if (!isfinite(r[gains[k].vr])) {
            snprintf(buf, len, "parameter %s = %g is not finite", gains[k].name, r[gains[k].vr]);
            return buf;
        }
    }
    return NULL;
}

/* Feedback torques tau and, when dtau_dx is given, their partials d tau_j / d x
 * (NUM_STATES), d tau_j / d u (NUM_INPUTS) and the explicit time derivative. */
static void feedback(const double *r, double t, const double *x, const double *u, double tau[2],
                     double dtau_dx[2][NUM_STATES], double dtau_du[2][NUM_INPUTS], double dtau_dt[2]) {
    const double gain = exp(r[VR_GAIN_RATE] * t);
    const double kp[2][2] = {{r[VR_KP1], r[VR_KP12]}, {r[VR_KP21], r[VR_KP2]}};
    const double kd[2][2] = {{r[VR_KD1], r[VR_KD12]}, {r[VR_KD21], r[VR_KD2]}};
    static const int theta_x[2] = {X_THETA1, X_THETA2}, omega_x[2] = {X_OMEGA1, X_OMEGA2};
    static const int theta_ref_u[2] = {U_THETA1_REF, U_THETA2_REF};
    static const int omega_ref_u[2] = {U_OMEGA1_REF, U_OMEGA2_REF};
    static const int uff_u[2] = {U_U_FF_PIVOT, U_U_FF_MOTOR};
    double e[2], de[2];
    for (int k = 0; k < 2; k++) {
        e[k] = u[theta_ref_u[k]] - x[theta_x[k]];
        de[k] = u[omega_ref_u[k]] - x[omega_x[k]];
    }
    if (dtau_dx) {
        memset(dtau_dx, 0, sizeof(double) * 2 * NUM_STATES);
        memset(dtau_du, 0, sizeof(double) * 2 * NUM_INPUTS);
    }
    for (int j = 0; j < 2; j++) {
        double pd = 0.0;
        for (int k = 0; k < 2; k++) pd += kp[j][k] * e[k] + kd[j][k] * de[k];
        tau[j] = u[uff_u[j]] + gain * pd;
        if (!dtau_dx) continue;
        dtau_du[j][uff_u[j]] = 1.0;
        for (int k = 0; k < 2; k++) {
            dtau_dx[j][theta_x[k]] = -gain * kp[j][k];
            dtau_dx[j][omega_x[k]] = -gain * kd[j][k];
            dtau_du[j][theta_ref_u[k]] = gain * kp[j][k];
            dtau_du[j][omega_ref_u[k]] = gain * kd[j][k];
        }
        dtau_dt[j] = r[VR_GAIN_RATE] * gain * pd;
    }
}

void model_derivatives(const double *r, double t, const double *x, const double *u, double *dx) {
    IwipConstants c = iwip_constants(r);
    double tau[2];
    feedback(r, t, x, u, tau, NULL, NULL, NULL);
    dx[X_THETA1] = x[X_OMEGA1];
    dx[X_THETA2] = x[X_OMEGA2];
    iwip_accelerations(&c, x[X_THETA1], tau[0], tau[1], &dx[X_OMEGA1], &dx[X_OMEGA2]);
}

void model_jacobian(const double *r, double t, const double *x, const double *u,
                    double *dfdx, double *dfdu, double *dfdt) {
    IwipConstants c = iwip_constants(r);
    double tau[2], dtau_dt[2], da[2][3];
    double dtau_dx[2][NUM_STATES], dtau_du[2][NUM_INPUTS];
    feedback(r, t, x, u, tau, dtau_dx, dtau_du, dtau_dt);
    iwip_acceleration_partials(&c, x[X_THETA1], da[0], da[1]);
    memset(dfdx, 0, sizeof(double) * NUM_STATES * NUM_STATES);
    memset(dfdu, 0, sizeof(double) * NUM_STATES * NUM_INPUTS);
    memset(dfdt, 0, sizeof(double) * NUM_STATES);
    dfdx[X_THETA1 * NUM_STATES + X_OMEGA1] = 1.0;
    dfdx[X_THETA2 * NUM_STATES + X_OMEGA2] = 1.0;
    const int rows[2] = {X_OMEGA1, X_OMEGA2};
    for (int a = 0; a < 2; a++) {
        double *fx = dfdx + rows[a] * NUM_STATES, *fu = dfdu + rows[a] * NUM_INPUTS;
        fx[X_THETA1] += da[a][0];
        for (int j = 0; j < 2; j++) { /* chain rule through tau_pivot (j = 0) and tau_motor */
            for (int k = 0; k < NUM_STATES; k++) fx[k] += da[a][1 + j] * dtau_dx[j][k];
            for (int k = 0; k < NUM_INPUTS; k++) fu[k] += da[a][1 + j] * dtau_du[j][k];
            dfdt[rows[a]] += da[a][1 + j] * dtau_dt[j];
        }
    }
}

void model_outputs(const double *r, double t, const double *x, const double *u, double *y) {
    double tau[2];
    feedback(r, t, x, u, tau, NULL, NULL, NULL);
    y[Y_TAU_PIVOT] = tau[0];
    y[Y_TAU_MOTOR] = tau[1];
}

void model_output_jacobian(const double *r, double t, const double *x, const double *u,
                           double *dydx, double *dydu) {
    double tau[2], dtau_dt[2];
    double dtau_dx[2][NUM_STATES], dtau_du[2][NUM_INPUTS];
    feedback(r, t, x, u, tau, dtau_dx, dtau_du, dtau_dt);
    memcpy(dydx + Y_TAU_PIVOT * NUM_STATES, dtau_dx[0], sizeof dtau_dx[0]);
    memcpy(dydx + Y_TAU_MOTOR * NUM_STATES, dtau_dx[1], sizeof dtau_dx[1]);
    memcpy(dydu + Y_TAU_PIVOT * NUM_INPUTS, dtau_du[0], sizeof dtau_du[0]);
    memcpy(dydu + Y_TAU_MOTOR * NUM_INPUTS, dtau_du[1], sizeof dtau_du[1]);
}
