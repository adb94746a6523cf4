/* The native trial loop: a whole co-simulation trial over any FMI 2.0 FMU.
 *
 * The Python master (ilc/master/native.py) passes the FMU's own function
 * pointers (fmi2SetReal, fmi2GetReal, fmi2SetRealInputDerivatives, fmi2DoStep
 * of the library fmpy loaded), the component, and preallocated row-major
 * buffers; the loop runs every communication step without returning to
 * Python.  The calls, their order and the status handling are those of the
 * Python loops in ilc/master/runner.py, and the sampled controller does the
 * same floating-point operations in the same order, so both loops give
 * bitwise the same outputs (built with -ffp-contract=off: no fused
 * multiply-add may change a rounding).
 *
 * Statuses: the calls of one step are made in full and their statuses
 * OR-ed, as the Python loops do; a result above fmi2Warning stops the trial
 * and is reported with the step index and which exchange failed.  Log
 * messages go through the FMU's logger callback, which fmpy installed at
 * instantiation, exactly as they do from Python.
 */
#include <math.h>
#include <stddef.h>

#include "fmi2Functions.h"
#include "trial_loop.h"

typedef struct {
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealInputDerivativesTYPE *set_derivatives;
    fmi2DoStepTYPE *do_step;
} Api;

static int api_from(Api *api, void *const functions[4]) {
    /* object pointers to function pointers: the FMI library's symbols as ctypes found them */
    *(void **)(&api->set_real) = functions[0];
    *(void **)(&api->get_real) = functions[1];
    *(void **)(&api->set_derivatives) = functions[2];
    *(void **)(&api->do_step) = functions[3];
    return api->set_real && api->get_real && api->do_step;
}

static int fail(IlcTrialFailure *failure, int status, int where, long step) {
    if (failure) {
        failure->status = status;
        failure->where = where;
        failure->step = step;
    }
    return status;
}

int ilc_trial_loop_version(void) { return ILC_TRIAL_LOOP_VERSION; }

int ilc_trial_open(void *const functions[4], void *component, size_t n_steps,
                   const double *t, double h,
                   const unsigned int *vr_in, size_t n_in, const double *values,
                   const unsigned int *vr_der, const int *order, size_t n_der,
                   const double *derivatives,
                   const unsigned int *vr_out, size_t n_out, double *outputs,
                   IlcTrialFailure *failure) {
    Api api;
    fmi2Component c = component;
    fail(failure, fmi2OK, ILC_FAILED_NOWHERE, -1);
    if (!api_from(&api, functions) || (n_der && !api.set_derivatives))
        return fail(failure, fmi2Error, ILC_FAILED_ARGUMENTS, -1);
    int s = api.set_real(c, vr_in, n_in, values);
    if (n_der) s |= api.set_derivatives(c, vr_der, n_der, order, derivatives);
    s |= api.get_real(c, vr_out, n_out, outputs);
    if (s > fmi2Warning) return fail(failure, s, ILC_FAILED_START, -1);
    for (size_t i = 0; i < n_steps; i++) {
        s = api.do_step(c, t[i], h, fmi2True);
        if (s > fmi2Warning) return fail(failure, s, ILC_FAILED_STEP, (long)i);
        const size_t j = i + 1;
        s = api.set_real(c, vr_in, n_in, values + j * n_in);
        if (n_der) s |= api.set_derivatives(c, vr_der, n_der, order, derivatives + j * n_der);
        s |= api.get_real(c, vr_out, n_out, outputs + j * n_out);
        if (s > fmi2Warning) return fail(failure, s, ILC_FAILED_EXCHANGE, (long)j);
    }
    return fmi2OK;
}

/* The measured channel: quantised to its step (round half up), then noise added. */
static double measured(double y, double quantum, const double *noise) {
    if (quantum > 0.0) y = floor(y / quantum + 0.5) * quantum;
    if (noise) y += *noise;
    return y;
}

int ilc_trial_sampled(void *const functions[4], void *component, size_t n_steps,
                      const double *t, double h,
                      const unsigned int *vr_in, size_t n_in, double *values,
                      const double *base,
                      const unsigned int *vr_der, const int *order, size_t n_der,
                      const double *derivatives,
                      const unsigned int *vr_out, size_t n_out, double *outputs,
                      const IlcSampledController *ctl, IlcTrialFailure *failure) {
    Api api;
    fmi2Component c = component;
    fail(failure, fmi2OK, ILC_FAILED_NOWHERE, -1);
    const size_t n_meas = ctl ? ctl->n_measured : 0;
    if (!api_from(&api, functions) || (n_der && !api.set_derivatives) || !ctl
        || n_in > ILC_MAX_CHANNELS || n_meas > n_out || n_meas > ILC_MAX_CHANNELS
        || ctl->period < 1 || ctl->delay < 0 || ctl->delay > 1)
        return fail(failure, fmi2Error, ILC_FAILED_ARGUMENTS, -1);
    double held[ILC_MAX_CHANNELS] = {0.0}, pending[ILC_MAX_CHANNELS] = {0.0};
    double ym[ILC_MAX_CHANNELS], fresh[ILC_MAX_CHANNELS];

    int s = api.get_real(c, vr_out, n_out, outputs);
    if (s > fmi2Warning) return fail(failure, s, ILC_FAILED_READ, -1);
    for (size_t i = 0; i <= n_steps; i++) {
        const double *y = outputs + i * n_out, *r = ctl->reference + i * n_meas;
        double *v = values + i * n_in;
        if (i % (size_t)ctl->period == 0) {
            const double *noise = ctl->noise ? ctl->noise + i * n_meas : NULL;
            for (size_t j = 0; j < n_meas; j++)
                ym[j] = measured(y[j], ctl->quantum ? ctl->quantum[j] : 0.0,
                                 noise ? noise + j : NULL);
            /* the previous sample's output: pending under the delay, else the held one */
            const double *last = ctl->delay ? pending : held;
            for (size_t k = 0; k < n_in; k++) {
                const double *gain = ctl->gain + k * n_meas;
                double u = 0.0;
                /* only the non-zero gains, summed in column order */
                for (size_t j = 0; j < n_meas; j++)
                    if (gain[j] != 0.0) u += gain[j] * (r[j] - ym[j]);
                u *= ctl->weight[i];
                if (ctl->previous_gain) {
                    const double *prev = ctl->previous_gain + k * n_in;
                    double p = 0.0;
                    int any = 0;
                    for (size_t l = 0; l < n_in; l++)
                        if (prev[l] != 0.0) {
                            p += prev[l] * last[l];
                            any = 1;
                        }
                    if (any) u -= p;
                }
                fresh[k] = u;
            }
            /* every channel's new output is computed from the old ones before any moves */
            for (size_t k = 0; k < n_in; k++) {
                if (ctl->delay) {
                    held[k] = pending[k];
                    pending[k] = fresh[k];
                } else {
                    held[k] = fresh[k];
                }
            }
        }
        for (size_t k = 0; k < n_in; k++) v[k] = base[i * n_in + k] + held[k];
        if (i == n_steps) break;
        s = api.set_real(c, vr_in, n_in, v);
        if (n_der) s |= api.set_derivatives(c, vr_der, n_der, order, derivatives + i * n_der);
        s |= api.do_step(c, t[i], h, fmi2True);
        s |= api.get_real(c, vr_out, n_out, outputs + (i + 1) * n_out);
        if (s > fmi2Warning) return fail(failure, s, ILC_FAILED_STEP, (long)i);
    }
    return fmi2OK;
}

/* Input derivatives of ilc.fmi.interpolation.input_polynomials, bit for bit: the same
 * integer-weighted stencil sums in the same order as scipy's CSR product (starting from 0,
 * adding w * u column by column), then divided by the same divisors db and dc. */
int ilc_input_polynomials(const double *u, size_t rows, size_t cols, double h, int order,
                          double db, double dc, double *du, double *d2u, size_t ld) {
    static const double first[3] = {-3.0, 4.0, -1.0}, last[3] = {-1.0, 0.0, 1.0},
                        second[3] = {1.0, -2.0, 1.0};
    if (rows < 2 || order < 0 || order > 2 || (order == 2 && rows < 3) || ld < cols) return -1;
    const size_t n = rows - 1;
    for (size_t i = 0; i < n; i++) {
        for (size_t k = 0; k < cols; k++) {
            double b = 0.0, c = 0.0;
            if (order == 1) {
                b += -1.0 * u[i * cols + k];
                b += 1.0 * u[(i + 1) * cols + k];
            } else if (order == 2) {
                const size_t start = i < n - 2 ? i : n - 2;
                const double *wb = i == n - 1 ? last : first;
                for (size_t m = 0; m < 3; m++) {
                    const double x = u[(start + m) * cols + k];
                    b += wb[m] * x;
                    c += second[m] * x;
                }
            }
            du[i * ld + k] = b / db;
            d2u[i * ld + k] = c / dc;
        }
    }
    for (size_t k = 0; k < cols; k++) {
        du[n * ld + k] = du[(n - 1) * ld + k] + d2u[(n - 1) * ld + k] * h;
        d2u[n * ld + k] = d2u[(n - 1) * ld + k];
    }
    return 0;
}
