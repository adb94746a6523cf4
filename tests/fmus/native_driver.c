/* The native trial loop (fmu/native/trial_loop.c) driven from C over the oscillator test FMU
 * (tests/fmus/oscillator/oscillator.c) linked into the same executable, for a sanitised
 * build (tests/test_native_loop.py compiles all three with -fsanitize=address,undefined).
 * Exercises every entry point, a failing FMU and refused arguments; exits non-zero on any
 * unexpected result (the sanitizers abort on any memory or undefined-behaviour error). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "trial_loop.h"

#define GUID "{5b0c3f7e-2d4a-4e61-9a7b-0c1d2e3f4a5b}"
#define N 200
#define FAIL(...) do { fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); return 1; } while (0)

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)name; (void)status; (void)category; (void)message;
}

static int initialise(fmi2Component c, double fail_time) {
    const fmi2ValueReference vr[5] = {6, 7, 8, 9, 13};
    const double start[5] = {0.1, -0.2, 0.0, 0.5, fail_time};
    int s = fmi2Reset(c);
    s |= fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    s |= fmi2SetReal(c, vr, 5, start);
    s |= fmi2EnterInitializationMode(c);
    s |= fmi2ExitInitializationMode(c);
    return s;
}

int main(void) {
    static double t[N + 1], values[N + 1][2], base[N + 1][2], der[N + 1][4], out[N + 1][4];
    static double ref[N + 1][4], noise[N + 1][4], weight[N + 1];
    const double h = 1e-3, gain[2][4] = {{8, 0.5, 1, 0}, {0, 2, -0.1, 0.5}};
    const double quantum[4] = {1e-3, 1e-3, 0, 1e-2};
    const fmi2ValueReference vr_in[2] = {0, 1}, vr_der[4] = {0, 1, 0, 1}, vr_out[4] = {2, 3, 4, 5};
    const int order[4] = {1, 1, 2, 2};
    void *fns[4];
    *(fmi2SetRealTYPE **)&fns[0] = fmi2SetReal;
    *(fmi2GetRealTYPE **)&fns[1] = fmi2GetReal;
    *(fmi2SetRealInputDerivativesTYPE **)&fns[2] = fmi2SetRealInputDerivatives;
    *(fmi2DoStepTYPE **)&fns[3] = fmi2DoStep;
    for (int i = 0; i <= N; i++) {
        t[i] = i * h;
        base[i][0] = values[i][0] = sin(7 * t[i]);
        base[i][1] = values[i][1] = 0.5 * cos(3 * t[i]);
        for (int j = 0; j < 4; j++) {
            ref[i][j] = 0.1 * sin((j + 1) * t[i]);
            noise[i][j] = 1e-4 * sin(1e3 * t[i] + j);
        }
        weight[i] = exp(0.8 * t[i]);
    }
    if (ilc_trial_loop_version() != ILC_TRIAL_LOOP_VERSION) FAIL("version");
    if (ilc_input_polynomials(&values[0][0], N + 1, 2, h, 2, 2 * h, h * h, &der[0][0], &der[0][2], 4))
        FAIL("input polynomials refused");
    if (ilc_input_polynomials(&values[0][0], 2, 2, h, 2, 2 * h, h * h, &der[0][0], &der[0][2], 4) != -1)
        FAIL("input polynomials accepted order 2 on 2 nodes");

    const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("asan", fmi2CoSimulation, GUID, "", &cb, fmi2False, fmi2False);
    if (!c) FAIL("instantiate");
    IlcTrialFailure fail;

    if (initialise(c, -1.0)) FAIL("initialise");
    if (ilc_trial_open(fns, c, N, t, h, vr_in, 2, &values[0][0], vr_der, order, 4, &der[0][0],
                       vr_out, 4, &out[0][0], &fail) || fail.where != ILC_FAILED_NOWHERE)
        FAIL("open trial failed: status %d where %d step %ld", fail.status, fail.where, fail.step);
    for (int j = 0; j < 4; j++) if (!isfinite(out[N][j])) FAIL("open trial output not finite");

    const double previous[2][2] = {{0.0, 0.1}, {-0.2, 0.05}};
    IlcSampledController ctl = {4, &gain[0][0], weight, &ref[0][0], quantum, &noise[0][0], 3, 1,
                                &previous[0][0]};
    if (initialise(c, -1.0)) FAIL("initialise");
    if (ilc_trial_sampled(fns, c, N, t, h, vr_in, 2, &values[0][0], &base[0][0], vr_der, order,
                          4, &der[0][0], vr_out, 4, &out[0][0], &ctl, &fail))
        FAIL("sampled trial failed: status %d where %d step %ld", fail.status, fail.where, fail.step);
    if (values[0][0] != base[0][0] || values[N][0] == base[N][0]) FAIL("sampled feedback not applied");

    if (initialise(c, 0.05)) FAIL("initialise");
    if (ilc_trial_open(fns, c, N, t, h, vr_in, 2, &values[0][0], vr_der, order, 4, &der[0][0],
                       vr_out, 4, &out[0][0], &fail) != fmi2Error
        || fail.where != ILC_FAILED_STEP || fail.step != 50)
        FAIL("failing FMU: status %d where %d step %ld", fail.status, fail.where, fail.step);

    ctl.period = 0;
    if (ilc_trial_sampled(fns, c, N, t, h, vr_in, 2, &values[0][0], &base[0][0], vr_der, order,
                          4, &der[0][0], vr_out, 4, &out[0][0], &ctl, &fail) != fmi2Error
        || fail.where != ILC_FAILED_ARGUMENTS)
        FAIL("period 0 accepted");
    void *none[4] = {NULL, NULL, NULL, NULL};
    if (ilc_trial_open(none, c, N, t, h, vr_in, 2, &values[0][0], vr_der, order, 4, &der[0][0],
                       vr_out, 4, &out[0][0], &fail) != fmi2Error || fail.where != ILC_FAILED_ARGUMENTS)
        FAIL("missing functions accepted");
    fmi2FreeInstance(c);
    puts("native loop driver: ok");
    return 0;
}
