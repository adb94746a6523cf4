/* C benchmark loop for the project's FMUs: microseconds per 1 ms
 * communication step when the FMU is called directly (no Python).
 *
 *   bench_loop <Model.so> <guid> <resource-uri> <steps> <gain_rate> name=vr ... int:name=vr ...
 *
 * Plant: x0 = (0.3, 0, -0.5, 2), tau_pivot = 0.01 cos t, tau_motor = 0.02 sin 2t.
 * Closed loop: the paper's gains Kp = 80, Kd = 400 on both joints, the given
 * gain_rate, x0 = (0, 1, 3, 0), theta1_ref = sin 3t, theta2_ref = cos 3t, omega
 * refs their derivatives, u_ff = 0.  Per step: set input values and their first
 * and second derivatives, fmi2DoStep, get the four states.  Inputs are computed
 * before the clock starts.  Prints one line of key=value figures.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi_loader.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    if (status >= fmi2Warning) fprintf(stderr, "[%d] %s: %s\n", (int)status, instance, message);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s <lib.so> <guid> <resource-uri> <steps> <gain_rate> name=vr ...\n", argv[0]);
        return 2;
    }
    Fmi2Api F;
    VrTable V;
    const int n = atoi(argv[4]);
    const double gain_rate = atof(argv[5]);
    vr_table_parse(&V, argc - 6, argv + 6);
    if (n < 1 || fmi2_load(&F, argv[1]) != 0) return 2;
    const int cl = vr_has(&V, "Kp1");
    const int nu = cl ? 6 : 2;
    const double h = 1e-3;
    static const char *plant_in[2] = {"tau_pivot", "tau_motor"};
    static const char *cl_in[6] = {"u_ff_pivot", "u_ff_motor", "theta1_ref", "theta2_ref",
                                   "omega1_ref", "omega2_ref"};
    fmi2ValueReference vin[6], vout[4], vstart[4], vsteps = vr_of(&V, "int:integrator_steps");
    for (int k = 0; k < nu; k++) vin[k] = vr_of(&V, cl ? cl_in[k] : plant_in[k]);
    static const char *outs[4] = {"theta1", "theta2", "omega1", "omega2"};
    static const char *starts[4] = {"theta1_start", "theta2_start", "omega1_start", "omega2_start"};
    for (int i = 0; i < 4; i++) vout[i] = vr_of(&V, outs[i]), vstart[i] = vr_of(&V, starts[i]);

    double *u = malloc(sizeof(double) * 3 * nu * (size_t)n);
    if (!u) return 2;
    for (int k = 0; k < n; k++) {
        double t = k * h, *p = u + 3 * nu * (size_t)k; /* values, d1, d2 */
        if (!cl) {
            p[0] = 0.01 * cos(t), p[1] = 0.02 * sin(2 * t);
            p[2] = -0.01 * sin(t), p[3] = 0.04 * cos(2 * t);
            p[4] = -0.01 * cos(t), p[5] = -0.08 * sin(2 * t);
        } else {
            double s = sin(3 * t), c = cos(3 * t);
            double v[6] = {0, 0, s, c, 3 * c, -3 * s};
            double d1[6] = {0, 0, 3 * c, -3 * s, -9 * s, -9 * c};
            double d2[6] = {0, 0, -9 * s, -9 * c, -27 * c, 27 * s};
            for (int j = 0; j < 6; j++) p[j] = v[j], p[6 + j] = d1[j], p[12 + j] = d2[j];
        }
    }
    const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = F.Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False, fmi2False);
    if (!c) return 3;
    double x0p[4] = {0.3, 0.0, -0.5, 2.0}, x0c[4] = {0.0, 1.0, 3.0, 0.0};
    int ok = F.SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) == fmi2OK &&
             F.EnterInitializationMode(c) == fmi2OK &&
             F.SetReal(c, vstart, 4, cl ? x0c : x0p) == fmi2OK;
    if (ok && cl) {
        fmi2ValueReference g[5] = {vr_of(&V, "Kp1"), vr_of(&V, "Kp2"), vr_of(&V, "Kd1"),
                                   vr_of(&V, "Kd2"), vr_of(&V, "gain_rate")};
        double gv[5] = {80, 80, 400, 400, gain_rate};
        ok = F.SetReal(c, g, 5, gv) == fmi2OK;
    }
    ok = ok && F.ExitInitializationMode(c) == fmi2OK;
    fmi2Integer o1[6] = {1, 1, 1, 1, 1, 1}, o2[6] = {2, 2, 2, 2, 2, 2};
    double y[4] = {0}, checksum = 0;
    double t0 = now();
    for (int k = 0; ok && k < n; k++) {
        const double *p = u + 3 * nu * (size_t)k;
        ok = F.SetReal(c, vin, nu, p) == fmi2OK &&
             F.SetRealInputDerivatives(c, vin, nu, o1, p + nu) == fmi2OK &&
             F.SetRealInputDerivatives(c, vin, nu, o2, p + 2 * nu) == fmi2OK &&
             F.DoStep(c, k * h, h, fmi2True) == fmi2OK &&
             F.GetReal(c, vout, 4, y) == fmi2OK;
        checksum += y[0];
    }
    double elapsed = now() - t0;
    fmi2Integer steps = 0;
    F.GetInteger(c, &vsteps, 1, &steps);
    F.FreeInstance(c);
    fmi2_unload(&F);
    free(u);
    if (!ok) {
        fprintf(stderr, "simulation failed\n");
        return 1;
    }
    printf("us_per_step=%.3f internal_steps_per_step=%.3f steps=%d theta1_end=%.17g checksum=%.6g\n",
           1e6 * elapsed / n, (double)steps / n, n, y[0], checksum);
    return 0;
}
