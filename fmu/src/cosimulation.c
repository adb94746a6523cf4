/* Co-simulation layer: integrates the model's ODE between communication points
 * with the stiff RODAS4 integrator and the model's analytic Jacobian, feeding it
 * the inputs' interpolation polynomials. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "instance.h"

void instance_inputs_at(const ModelInstance *inst, double t, double *u, double *du_dt) {
    for (int k = 0; k < NUM_INPUTS; k++) {
        const double *der = inst->d.input_derivatives[k];
        const double dt = t - inst->d.input_anchor_time[k];
        /* u = u0 + sum_n der_n dt^n / n!,  du/dt = sum_n der_n dt^(n-1) / (n-1)! */
        double value = inst->d.r[INPUT_VRS[k]], slope = 0.0, term = 1.0;
        for (int n = 1; n <= MAX_INPUT_DERIVATIVE_ORDER; n++) {
            slope += der[n - 1] * term;  /* term = dt^(n-1)/(n-1)! */
            term *= dt / n;              /* term = dt^n/n! */
            value += der[n - 1] * term;
        }
        u[k] = value;
        if (du_dt) du_dt[k] = slope;
    }
}

void instance_get_states(const ModelInstance *inst, double *x) {
    for (int i = 0; i < NUM_STATES; i++) x[i] = inst->d.r[STATE_VRS[i]];
}

static void rhs(void *ctx, double t, const double *x, double *dx) {
    const ModelInstance *inst = ctx;
    double u[NUM_INPUTS > 0 ? NUM_INPUTS : 1];
    instance_inputs_at(inst, t, u, NULL);
    model_derivatives(inst->d.r, t, x, u, dx);
}

static void jacobian(void *ctx, double t, const double *x, double *dfdx, double *dfdt) {
    const ModelInstance *inst = ctx;
    double u[NUM_INPUTS], du[NUM_INPUTS], dfdu[NUM_STATES * NUM_INPUTS];
    instance_inputs_at(inst, t, u, du);
    model_jacobian(inst->d.r, t, x, u, dfdx, dfdu, dfdt);
    /* total time derivative: explicit part plus the inputs' motion */
    for (int i = 0; i < NUM_STATES; i++)
        for (int k = 0; k < NUM_INPUTS; k++) dfdt[i] += dfdu[i * NUM_INPUTS + k] * du[k];
}

int cosim_integrate(ModelInstance *inst, double t_end, char *msg, size_t msg_len) {
    double rtol = inst->d.tolerance > 0 ? inst->d.tolerance : inst->d.r[VR_REL_TOLERANCE];
    RosProblem problem = {NUM_STATES, rhs, jacobian, inst, rtol, rtol};
    double x[NUM_STATES];
    instance_get_states(inst, x);
    double t = inst->d.time;
    long accepted0 = inst->d.integrator.accepted, rejected0 = inst->d.integrator.rejected;
    int status = rodas4_integrate(&problem, &t, t_end, x, &inst->d.integrator, msg, msg_len);
    for (int i = 0; i < NUM_STATES; i++) {
        if (!isfinite(x[i])) {
            snprintf(msg, msg_len, "state %s became non-finite at t = %.17g",
                     REAL_VARIABLES[STATE_VRS[i]].name, t);
            return -1;
        }
    }
    for (int i = 0; i < NUM_STATES; i++) inst->d.r[STATE_VRS[i]] = x[i];
    inst->d.time = t;
    inst->d.integers[VR_INTEGRATOR_STEPS] += (int)(inst->d.integrator.accepted - accepted0);
    inst->d.integers[VR_INTEGRATOR_REJECTED_STEPS] += (int)(inst->d.integrator.rejected - rejected0);
    return status;
}
