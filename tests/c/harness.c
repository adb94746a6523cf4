/* C test harness for the project's FMUs (issue 2, section 9).
 *
 *   harness <binaries/linux64/Model.so> <guid> <resource-uri> name=vr ... int:name=vr ...
 *
 * dlopens the FMU's shared library and exercises it through the plain FMI 2.0
 * C API: co-simulation runs, a model-exchange explicit-Euler loop checked
 * against co-simulation, FMU state get/set/serialize, bad calls (NULL
 * component, NULL arrays, wrong state, bad sizes, hostile strings), several
 * interleaved instances against separate runs, many instances freed in
 * shuffled order, instances driven from several threads at once.  Exit status 0 only if every check passed.  Meant to be run
 * plain, built with -fsanitize=address,undefined, and under valgrind
 * (tests/test_c_harness.py does all three), so memory errors, leaks and UB in
 * the FMU show up as failures too.
 */
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_loader.h"

static Fmi2Api F;
static VrTable V;
static const char *GUID, *RESOURCES;
static int CLOSED_LOOP_MODEL;
static int failures, checks;

#define CHECK(cond, ...)                                                                     \
    do {                                                                                     \
        checks++;                                                                            \
        if (!(cond)) {                                                                       \
            failures++;                                                                      \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                  \
            fprintf(stderr, __VA_ARGS__);                                                    \
            fputc('\n', stderr);                                                             \
        }                                                                                    \
    } while (0)

/* ------------------------------------------------------------------ logger */

typedef struct {
    int errors, messages;
    char last_error[1024];
} LogState;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    LogState *ls = (LogState *)env;
    char buf[1024];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    if (getenv("HARNESS_VERBOSE"))
        fprintf(stderr, "[%d %s %s] %s\n", (int)status, instance ? instance : "?",
                category ? category : "?", buf);
    if (!ls) return;
    ls->messages++;
    if (status >= fmi2Error) {
        ls->errors++;
        snprintf(ls->last_error, sizeof ls->last_error, "%s", buf);
    }
}

static LogState LOG;
static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, &LOG};
/* canNotUseMemoryManagementFunctions="true": NULL allocators must be fine */
static const fmi2CallbackFunctions CALLBACKS_NO_ALLOC = {logger, NULL, NULL, NULL, &LOG};
/* a NULL logger must not crash an FMU that wants to report an error */
static const fmi2CallbackFunctions CALLBACKS_NO_LOGGER = {NULL, calloc, free, NULL, NULL};

/* expect fmi2Error and an error message containing `what` */
#define EXPECT_ERROR(call, what)                                                             \
    do {                                                                                     \
        int errors0_ = LOG.errors;                                                           \
        fmi2Status st_ = (call);                                                             \
        CHECK(st_ == fmi2Error, "%s returned %d", #call, (int)st_);                          \
        CHECK(LOG.errors > errors0_, "%s logged no error", #call);                           \
        CHECK(strstr(LOG.last_error, (what)) != NULL, "%s: message '%s' lacks '%s'", #call,  \
              LOG.last_error, (what));                                                       \
    } while (0)

#define EXPECT_OK(call)                                                                      \
    do {                                                                                     \
        fmi2Status st_ = (call);                                                             \
        CHECK(st_ == fmi2OK, "%s returned %d (last error: %s)", #call, (int)st_,             \
              LOG.last_error);                                                               \
    } while (0)

/* ------------------------------------------------------------------ model helpers */

static const char *STATE_NAMES[4] = {"theta1", "theta2", "omega1", "omega2"};
static fmi2ValueReference VR_STATES[4], VR_DERS[4], VR_START[4], VR_INPUTS[6];
static int N_INPUTS;
static fmi2ValueReference VR_STEPS;

static void init_vrs(void) {
    static const char *starts[4] = {"theta1_start", "theta2_start", "omega1_start", "omega2_start"};
    static const char *ders[4] = {"der_theta1", "der_theta2", "der_omega1", "der_omega2"};
    static const char *plant_in[2] = {"tau_pivot", "tau_motor"};
    static const char *cl_in[6] = {"u_ff_pivot", "u_ff_motor", "theta1_ref",
                                   "theta2_ref", "omega1_ref", "omega2_ref"};
    for (int i = 0; i < 4; i++) {
        VR_STATES[i] = vr_of(&V, STATE_NAMES[i]);
        VR_DERS[i] = vr_of(&V, ders[i]);
        VR_START[i] = vr_of(&V, starts[i]);
    }
    CLOSED_LOOP_MODEL = vr_has(&V, "Kp1");
    N_INPUTS = CLOSED_LOOP_MODEL ? 6 : 2;
    for (int k = 0; k < N_INPUTS; k++) VR_INPUTS[k] = vr_of(&V, CLOSED_LOOP_MODEL ? cl_in[k] : plant_in[k]);
    VR_STEPS = vr_of(&V, "int:integrator_steps");
}

typedef struct {
    double x0[4];
    double kp, kd, rate; /* closed loop only */
    double m1;           /* body mass */
} Setup;

static const Setup DEFAULT_SETUP = {{0.3, 0.0, -0.5, 2.0}, 80.0, 400.0, 0.8, 3.3081};
static const Setup OTHER_SETUP = {{-0.1, 1.0, 0.5, -3.0}, 20.0, 100.0, 0.0, 2.0};

static fmi2Component instantiate(fmi2Type type, const char *name, const fmi2CallbackFunctions *cb) {
    fmi2Component c = F.Instantiate(name, type, GUID, RESOURCES, cb, fmi2False, fmi2True);
    CHECK(c != NULL, "fmi2Instantiate(%s) returned NULL: %s", name, LOG.last_error);
    return c;
}

static int initialise(fmi2Component c, const Setup *s, int model_exchange) {
    fmi2Status st = F.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (st == fmi2OK) st = F.EnterInitializationMode(c);
    if (st == fmi2OK) st = F.SetReal(c, VR_START, 4, s->x0);
    fmi2ValueReference m1 = vr_of(&V, "m1");
    if (st == fmi2OK) st = F.SetReal(c, &m1, 1, &s->m1);
    if (st == fmi2OK && CLOSED_LOOP_MODEL) {
        fmi2ValueReference g[5] = {vr_of(&V, "Kp1"), vr_of(&V, "Kp2"), vr_of(&V, "Kd1"),
                                   vr_of(&V, "Kd2"), vr_of(&V, "gain_rate")};
        double gv[5] = {s->kp, s->kp, s->kd, s->kd, s->rate};
        st = F.SetReal(c, g, 5, gv);
    }
    if (st == fmi2OK) st = F.ExitInitializationMode(c);
    if (st == fmi2OK && model_exchange) st = F.EnterContinuousTimeMode(c);
    CHECK(st == fmi2OK, "initialisation failed: %s", LOG.last_error);
    return st == fmi2OK ? 0 : -1;
}

/* inputs at t: plant torques, or closed-loop references (with feedforward) */
static void inputs_at(double t, double u[6], double du[6], double d2u[6]) {
    if (!CLOSED_LOOP_MODEL) {
        u[0] = 0.01 * cos(t), du[0] = -0.01 * sin(t), d2u[0] = -0.01 * cos(t);
        u[1] = 0.02 * sin(2 * t), du[1] = 0.04 * cos(2 * t), d2u[1] = -0.08 * sin(2 * t);
        return;
    }
    double s = sin(3 * t), c = cos(3 * t);
    u[0] = 0.01 * c, du[0] = -0.03 * s, d2u[0] = -0.09 * c;
    u[1] = 0.0, du[1] = 0.0, d2u[1] = 0.0;
    u[2] = 0.2 * s, du[2] = 0.6 * c, d2u[2] = -1.8 * s;
    u[3] = c, du[3] = -3 * s, d2u[3] = -9 * c;
    u[4] = 0.6 * c, du[4] = -1.8 * s, d2u[4] = -5.4 * c;
    u[5] = -3 * s, du[5] = -9 * c, d2u[5] = 27 * s;
}

/* n co-simulation steps of h from step index k0, inputs and derivatives set
 * before each; outputs of every step appended to out (4 per step) if not NULL */
static int cs_steps(fmi2Component c, int k0, int n, double h, double *out) {
    fmi2Integer o1[6] = {1, 1, 1, 1, 1, 1}, o2[6] = {2, 2, 2, 2, 2, 2};
    for (int k = k0; k < k0 + n; k++) {
        double t = k * h, u[6], du[6], d2u[6];
        inputs_at(t, u, du, d2u);
        if (F.SetReal(c, VR_INPUTS, N_INPUTS, u) != fmi2OK) return -1;
        if (F.SetRealInputDerivatives(c, VR_INPUTS, N_INPUTS, o1, du) != fmi2OK) return -1;
        if (F.SetRealInputDerivatives(c, VR_INPUTS, N_INPUTS, o2, d2u) != fmi2OK) return -1;
        if (F.DoStep(c, t, h, fmi2True) != fmi2OK) return -1;
        if (out && F.GetReal(c, VR_STATES, 4, out + 4 * (k - k0)) != fmi2OK) return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------ sections */

static void test_api_strings(void) {
    CHECK(strcmp(F.GetTypesPlatform(), "default") == 0, "types platform %s", F.GetTypesPlatform());
    CHECK(strcmp(F.GetVersion(), "2.0") == 0, "version %s", F.GetVersion());
}

/* The closed loop's stiff feedback costs more internal steps per communication
 * step; fewer steps keep the valgrind run short. */
static int n_steps(int plant_steps) { return CLOSED_LOOP_MODEL ? plant_steps / 2 : plant_steps; }

static void test_cosimulation(void) {
    enum { NMAX = 300 };
    const int N = n_steps(NMAX);
    const double h = 1e-3;
    fmi2Component c = instantiate(fmi2CoSimulation, "cs", &CALLBACKS);
    if (!c) return;
    if (initialise(c, &DEFAULT_SETUP, 0) == 0) {
        static double out[4 * NMAX];
        CHECK(cs_steps(c, 0, N, h, out) == 0, "co-simulation failed: %s", LOG.last_error);
        for (int i = 0; i < 4 * N; i++) CHECK(isfinite(out[i]), "output %d not finite", i);
        double t = -1;
        EXPECT_OK(F.GetRealStatus(c, fmi2LastSuccessfulTime, &t));
        CHECK(t == (N - 1) * h + h, "time after the last step %.17g", t);
        fmi2Integer steps = -1;
        EXPECT_OK(F.GetInteger(c, &VR_STEPS, 1, &steps));
        CHECK(steps >= N, "integrator_steps %d < communication steps %d", (int)steps, N);
        /* pendulum moves: not stuck at the start */
        CHECK(fabs(out[4 * (N - 1)] - DEFAULT_SETUP.x0[0]) > 1e-3, "theta1 did not move");
        EXPECT_OK(F.Terminate(c));
    }
    F.FreeInstance(c);
}

/* ME: explicit Euler with constant inputs vs. co-simulation of the same problem */
static void test_model_exchange_euler(void) {
    const double he = CLOSED_LOOP_MODEL ? 2e-7 : 1e-5; /* stable: |lambda| he <= 0.2 */
    const int n = 10000;
    const double T = he * n;
    double u[6] = {0.004, -0.01, 0.2, -0.5, 0.1, 0.3};
    double x[4], dx[4], y[4];

    fmi2Component m = instantiate(fmi2ModelExchange, "me", &CALLBACKS_NO_ALLOC);
    fmi2Component s = instantiate(fmi2CoSimulation, "cs-ref", &CALLBACKS);
    if (!m || !s) goto done;
    if (initialise(m, &DEFAULT_SETUP, 1) || initialise(s, &DEFAULT_SETUP, 0)) goto done;
    EXPECT_OK(F.SetReal(m, VR_INPUTS, N_INPUTS, u));
    EXPECT_OK(F.GetContinuousStates(m, x, 4));
    for (int i = 0; i < 4; i++) CHECK(x[i] == DEFAULT_SETUP.x0[i], "start state %d = %g", i, x[i]);
    double nominal[4];
    EXPECT_OK(F.GetNominalsOfContinuousStates(m, nominal, 4));
    for (int k = 0; k < n; k++) {
        fmi2Boolean enter = fmi2True, term = fmi2True;
        if (F.SetTime(m, k * he) != fmi2OK || F.SetContinuousStates(m, x, 4) != fmi2OK ||
            F.GetDerivatives(m, dx, 4) != fmi2OK) {
            CHECK(0, "ME step %d failed: %s", k, LOG.last_error);
            break;
        }
        for (int i = 0; i < 4; i++) x[i] += he * dx[i];
        if (F.CompletedIntegratorStep(m, fmi2True, &enter, &term) != fmi2OK || enter || term) {
            CHECK(0, "fmi2CompletedIntegratorStep at %d", k);
            break;
        }
    }
    EXPECT_OK(F.SetTime(m, T));
    EXPECT_OK(F.SetContinuousStates(m, x, 4));
    EXPECT_OK(F.GetReal(m, VR_STATES, 4, y));
    for (int i = 0; i < 4; i++) CHECK(y[i] == x[i], "ME output %s != state", STATE_NAMES[i]);
    /* directional derivatives in ME are finite and the state->derivative identity holds */
    double seed = 1.0, dd = 0;
    EXPECT_OK(F.GetDirectionalDerivative(m, &VR_DERS[0], 1, &VR_STATES[2], 1, &seed, &dd));
    CHECK(dd == 1.0, "d der_theta1 / d omega1 = %g", dd);

    EXPECT_OK(F.SetReal(s, VR_INPUTS, N_INPUTS, u));
    EXPECT_OK(F.DoStep(s, 0.0, T, fmi2True));
    double ref[4];
    EXPECT_OK(F.GetReal(s, VR_STATES, 4, ref));
    for (int i = 0; i < 4; i++) {
        double scale = fmax(1.0, fabs(ref[i]));
        CHECK(fabs(x[i] - ref[i]) <= 1e-3 * scale, "Euler %s = %.9g vs CS %.9g", STATE_NAMES[i],
              x[i], ref[i]);
    }
    fmi2EventInfo ei;
    EXPECT_OK(F.EnterEventMode(m));
    EXPECT_OK(F.NewDiscreteStates(m, &ei));
    CHECK(!ei.newDiscreteStatesNeeded && !ei.terminateSimulation, "event info");
    EXPECT_OK(F.EnterContinuousTimeMode(m));
    EXPECT_OK(F.Terminate(m));
done:
    F.FreeInstance(m);
    F.FreeInstance(s);
}

static void test_fmu_state(void) {
    enum { NMAX = 60 };
    const int N = n_steps(NMAX), W = n_steps(100);
    const double h = 1e-3;
    static double a[4 * NMAX], b[4 * NMAX], c2[4 * NMAX], d[4 * NMAX];
    fmi2Component c = instantiate(fmi2CoSimulation, "state", &CALLBACKS);
    fmi2Component o = instantiate(fmi2CoSimulation, "state-other", &CALLBACKS_NO_ALLOC);
    fmi2FMUstate st = NULL, st2 = NULL, st3 = NULL;
    fmi2Byte *buf1 = NULL, *buf2 = NULL;
    if (!c || !o) goto done;
    if (initialise(c, &DEFAULT_SETUP, 0) || initialise(o, &OTHER_SETUP, 0)) goto done;
    CHECK(cs_steps(c, 0, W, h, NULL) == 0, "warm-up");
    EXPECT_OK(F.GetFMUstate(c, &st));
    CHECK(st != NULL, "no state");
    CHECK(cs_steps(c, W, N, h, a) == 0, "run a");
    EXPECT_OK(F.SetFMUstate(c, st));
    CHECK(cs_steps(c, W, N, h, b) == 0, "run b");
    CHECK(memcmp(a, b, (size_t)(4 * N) * sizeof a[0]) == 0, "restored run differs");

    size_t size = 0;
    EXPECT_OK(F.SerializedFMUstateSize(c, st, &size));
    CHECK(size > 0 && size < (1u << 20), "serialized size %zu", size);
    buf1 = malloc(size);
    buf2 = malloc(size);
    if (!buf1 || !buf2) goto done;
    memset(buf2, 0xA5, size);
    EXPECT_OK(F.SerializeFMUstate(c, st, buf1, size));
    EXPECT_OK(F.SerializeFMUstate(c, st, buf2, size));
    /* byte-identical (also: no uninitialised padding bytes, which valgrind flags here) */
    CHECK(memcmp(buf1, buf2, size) == 0, "two serializations differ");
    EXPECT_OK(F.DeSerializeFMUstate(o, buf1, size, &st2));
    EXPECT_OK(F.SetFMUstate(o, st2));
    CHECK(cs_steps(o, W, N, h, c2) == 0, "run c");
    CHECK(memcmp(a, c2, (size_t)(4 * N) * sizeof a[0]) == 0, "deserialized run in another instance differs");
    /* fmi2GetFMUstate into an existing state overwrites it */
    EXPECT_OK(F.GetFMUstate(c, &st2));
    EXPECT_OK(F.SetFMUstate(c, st));
    EXPECT_OK(F.GetFMUstate(c, &st3));
    EXPECT_OK(F.SetFMUstate(o, st3));
    CHECK(cs_steps(o, W, N, h, d) == 0, "run d");
    CHECK(memcmp(a, d, (size_t)(4 * N) * sizeof a[0]) == 0, "state copied via a second get differs");
    /* a state saved in the error state restores the error state, and back */
    EXPECT_ERROR(F.DoStep(c, 42.0, h, fmi2True), "fmi2DoStep");
    EXPECT_OK(F.SetFMUstate(c, st));
    CHECK(cs_steps(c, W, N, h, b) == 0, "run after recovering from the error state");
    CHECK(memcmp(a, b, (size_t)(4 * N) * sizeof a[0]) == 0, "run after recovery differs");
    EXPECT_OK(F.FreeFMUstate(c, &st));
    CHECK(st == NULL, "fmi2FreeFMUstate did not clear the pointer");
    EXPECT_OK(F.FreeFMUstate(c, &st)); /* freeing a NULL state is a no-op */
    EXPECT_OK(F.FreeFMUstate(o, &st2));
    EXPECT_OK(F.FreeFMUstate(o, &st3));
    EXPECT_OK(F.FreeFMUstate(o, NULL));
done:
    free(buf1);
    free(buf2);
    F.FreeInstance(c);
    F.FreeInstance(o);
}

/* reset, then initialise again */
static void recover(fmi2Component c, int model_exchange) {
    EXPECT_OK(F.Reset(c));
    initialise(c, &DEFAULT_SETUP, model_exchange);
}

static void test_bad_calls(void) {
    double v[8] = {0}, x[4] = {0};
    fmi2ValueReference vr = VR_STATES[0], bad_vr = 99999;
    fmi2Integer iv = 0, order = 1;
    fmi2Boolean bv = 0;
    fmi2String sv = NULL;
    fmi2FMUstate st = NULL;
    size_t size = 0;
    fmi2Status status;
    fmi2Real r;
    fmi2Boolean b1, b2;
    fmi2EventInfo ei;
    fmi2Byte bytes[16] = {0};

    /* NULL component: every function returns an error, nothing crashes */
    const fmi2Component z = NULL;
    CHECK(F.SetDebugLogging(z, fmi2True, 0, NULL) == fmi2Error, "null c");
    CHECK(F.SetupExperiment(z, fmi2False, 0, 0, fmi2False, 0) == fmi2Error, "null c");
    CHECK(F.EnterInitializationMode(z) == fmi2Error, "null c");
    CHECK(F.ExitInitializationMode(z) == fmi2Error, "null c");
    CHECK(F.Terminate(z) == fmi2Error, "null c");
    CHECK(F.Reset(z) == fmi2Error, "null c");
    CHECK(F.GetReal(z, &vr, 1, v) == fmi2Error, "null c");
    CHECK(F.SetReal(z, &vr, 1, v) == fmi2Error, "null c");
    CHECK(F.GetInteger(z, &vr, 1, &iv) == fmi2Error, "null c");
    CHECK(F.SetInteger(z, &vr, 1, &iv) == fmi2Error, "null c");
    CHECK(F.GetBoolean(z, &vr, 1, &bv) == fmi2Error, "null c");
    CHECK(F.SetBoolean(z, &vr, 1, &bv) == fmi2Error, "null c");
    CHECK(F.GetString(z, &vr, 1, &sv) == fmi2Error, "null c");
    CHECK(F.SetString(z, &vr, 1, &sv) == fmi2Error, "null c");
    CHECK(F.GetFMUstate(z, &st) == fmi2Error, "null c");
    CHECK(F.SetFMUstate(z, st) == fmi2Error, "null c");
    CHECK(F.FreeFMUstate(z, &st) == fmi2Error, "null c");
    CHECK(F.SerializedFMUstateSize(z, st, &size) == fmi2Error, "null c");
    CHECK(F.SerializeFMUstate(z, st, bytes, sizeof bytes) == fmi2Error, "null c");
    CHECK(F.DeSerializeFMUstate(z, bytes, sizeof bytes, &st) == fmi2Error, "null c");
    CHECK(F.GetDirectionalDerivative(z, &vr, 1, &vr, 1, v, v) == fmi2Error, "null c");
    CHECK(F.EnterEventMode(z) == fmi2Error, "null c");
    CHECK(F.NewDiscreteStates(z, &ei) == fmi2Error, "null c");
    CHECK(F.EnterContinuousTimeMode(z) == fmi2Error, "null c");
    CHECK(F.CompletedIntegratorStep(z, fmi2True, &b1, &b2) == fmi2Error, "null c");
    CHECK(F.SetTime(z, 0) == fmi2Error, "null c");
    CHECK(F.SetContinuousStates(z, x, 4) == fmi2Error, "null c");
    CHECK(F.GetDerivatives(z, x, 4) == fmi2Error, "null c");
    CHECK(F.GetEventIndicators(z, x, 0) == fmi2Error, "null c");
    CHECK(F.GetContinuousStates(z, x, 4) == fmi2Error, "null c");
    CHECK(F.GetNominalsOfContinuousStates(z, x, 4) == fmi2Error, "null c");
    CHECK(F.SetRealInputDerivatives(z, &vr, 1, &order, v) == fmi2Error, "null c");
    CHECK(F.GetRealOutputDerivatives(z, &vr, 1, &order, v) == fmi2Error, "null c");
    CHECK(F.DoStep(z, 0, 1e-3, fmi2True) == fmi2Error, "null c");
    CHECK(F.CancelStep(z) == fmi2Error, "null c");
    CHECK(F.GetStatus(z, fmi2DoStepStatus, &status) == fmi2Error, "null c");
    CHECK(F.GetRealStatus(z, fmi2LastSuccessfulTime, &r) == fmi2Error, "null c");
    CHECK(F.GetIntegerStatus(z, fmi2DoStepStatus, &iv) == fmi2Error, "null c");
    CHECK(F.GetBooleanStatus(z, fmi2Terminated, &bv) == fmi2Error, "null c");
    CHECK(F.GetStringStatus(z, fmi2PendingStatus, &sv) == fmi2Error, "null c");
    F.FreeInstance(NULL);

    /* instantiation failures return NULL */
    CHECK(F.Instantiate(NULL, fmi2CoSimulation, GUID, RESOURCES, &CALLBACKS, 0, 1) == NULL, "null name");
    CHECK(F.Instantiate("", fmi2CoSimulation, GUID, RESOURCES, &CALLBACKS, 0, 1) == NULL, "empty name");
    CHECK(F.Instantiate("x", fmi2CoSimulation, NULL, RESOURCES, &CALLBACKS, 0, 1) == NULL, "null guid");
    CHECK(F.Instantiate("x", fmi2CoSimulation, "%s%s%s%n%n", RESOURCES, &CALLBACKS, 0, 1) == NULL,
          "format-string guid");
    CHECK(strstr(LOG.last_error, "%s%s%s%n%n") != NULL, "guid not echoed verbatim: %s", LOG.last_error);
    CHECK(F.Instantiate("x", (fmi2Type)7, GUID, RESOURCES, &CALLBACKS, 0, 1) == NULL, "bad type");
    CHECK(F.Instantiate("x", fmi2CoSimulation, "{bad}", RESOURCES, &CALLBACKS_NO_LOGGER, 0, 1) == NULL,
          "bad guid, no logger");
    CHECK(F.Instantiate("x", fmi2CoSimulation, "{bad}", RESOURCES, NULL, 0, 1) == NULL,
          "bad guid, no callbacks");

    /* hostile instance name: long, with printf directives */
    static char longname[20000];
    for (size_t i = 0; i + 1 < sizeof longname; i++) longname[i] = "%n%s"[i % 4];
    longname[sizeof longname - 1] = '\0';
    fmi2Component c = instantiate(fmi2CoSimulation, longname, &CALLBACKS);
    if (c) {
        EXPECT_ERROR(F.DoStep(c, 0.0, 1e-3, fmi2True), "fmi2DoStep");
        F.FreeInstance(c);
    }

    /* no logger, no allocators: errors are returned without crashing */
    c = instantiate(fmi2CoSimulation, "quiet", &CALLBACKS_NO_LOGGER);
    if (c) {
        CHECK(F.DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep before init");
        CHECK(F.Reset(c) == fmi2OK, "reset");
        F.FreeInstance(c);
    }
    c = F.Instantiate("nocallbacks", fmi2CoSimulation, GUID, RESOURCES, NULL, 0, 1);
    if (c) { /* accepted: must survive an error without a logger */
        CHECK(F.GetReal(c, &bad_vr, 1, v) == fmi2Error, "unknown vr");
        F.FreeInstance(c);
    }

    /* co-simulation instance: NULL arrays, bad sizes, wrong states */
    c = instantiate(fmi2CoSimulation, "bad", &CALLBACKS);
    if (!c) return;
    EXPECT_ERROR(F.GetReal(c, &vr, 1, v), "fmi2GetReal"); /* before initialisation */
    EXPECT_OK(F.Reset(c));
    initialise(c, &DEFAULT_SETUP, 0);
    EXPECT_OK(F.GetReal(c, NULL, 0, NULL)); /* nothing asked: fine */
    EXPECT_OK(F.SetReal(c, NULL, 0, NULL));
    EXPECT_ERROR(F.GetReal(c, NULL, 1, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetReal(c, &vr, 1, NULL), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SetReal(c, &VR_INPUTS[0], 1, NULL), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SetReal(c, NULL, 1, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetInteger(c, NULL, 1, &iv), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetInteger(c, &VR_STEPS, 1, NULL), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SetInteger(c, NULL, 1, &iv), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetBoolean(c, NULL, 1, &bv), "value reference");
    recover(c, 0);
    EXPECT_ERROR(F.GetString(c, &vr, 1, NULL), "value reference");
    recover(c, 0);
    EXPECT_ERROR(F.SetRealInputDerivatives(c, NULL, 1, &order, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SetRealInputDerivatives(c, &VR_INPUTS[0], 1, NULL, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SetRealInputDerivatives(c, &VR_INPUTS[0], 1, &order, NULL), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetDirectionalDerivative(c, NULL, 1, &VR_INPUTS[0], 1, v, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetDirectionalDerivative(c, &VR_STATES[0], 1, &VR_INPUTS[0], 1, NULL, v), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.GetDirectionalDerivative(c, &VR_STATES[0], 1, &VR_INPUTS[0], 1, v, NULL), "NULL");
    recover(c, 0);
    {   /* more knowns than exist */
        fmi2ValueReference many[40];
        double seeds[40] = {0}, outv[1];
        for (int i = 0; i < 40; i++) many[i] = VR_INPUTS[0];
        EXPECT_ERROR(F.GetDirectionalDerivative(c, &VR_STATES[0], 1, many, 40, seeds, outv), "known");
        recover(c, 0);
    }
    EXPECT_ERROR(F.SetDebugLogging(c, fmi2True, 2, NULL), "NULL");
    recover(c, 0);
    {
        fmi2String cats[2] = {"logAll", NULL};
        EXPECT_ERROR(F.SetDebugLogging(c, fmi2True, 2, cats), "category");
        recover(c, 0);
    }
    EXPECT_ERROR(F.DoStep(c, 0.0, 0.0, fmi2True), "step size");
    recover(c, 0);
    EXPECT_ERROR(F.DoStep(c, 0.0, -1.0, fmi2True), "step size");
    recover(c, 0);
    EXPECT_ERROR(F.DoStep(c, 0.0, NAN, fmi2True), "step size");
    recover(c, 0);
    EXPECT_ERROR(F.DoStep(c, 1.0, 1e-3, fmi2True), "time");
    recover(c, 0);
    EXPECT_ERROR(F.GetFMUstate(c, NULL), "FMUstate");
    recover(c, 0);
    EXPECT_ERROR(F.SerializedFMUstateSize(c, NULL, &size), "NULL");
    recover(c, 0);
    EXPECT_OK(F.GetFMUstate(c, &st));
    EXPECT_ERROR(F.SerializedFMUstateSize(c, st, NULL), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.SerializeFMUstate(c, st, bytes, sizeof bytes), "small");
    recover(c, 0);
    EXPECT_ERROR(F.SerializeFMUstate(c, st, NULL, 4096), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.DeSerializeFMUstate(c, NULL, 100, &st), "NULL");
    recover(c, 0);
    EXPECT_ERROR(F.DeSerializeFMUstate(c, bytes, 0, &st), "bytes");
    recover(c, 0);
    EXPECT_ERROR(F.DeSerializeFMUstate(c, bytes, sizeof bytes, NULL), "NULL");
    recover(c, 0);
    {   /* right size, garbage content */
        EXPECT_OK(F.SerializedFMUstateSize(c, st, &size));
        fmi2Byte *junk = malloc(size);
        if (junk) {
            for (size_t i = 0; i < size; i++) junk[i] = (fmi2Byte)(i * 37 + 11);
            EXPECT_ERROR(F.DeSerializeFMUstate(c, junk, size, &st), "not from this FMU");
            recover(c, 0);
            free(junk);
        }
    }
    EXPECT_ERROR(F.SetFMUstate(c, NULL), "FMUstate");
    recover(c, 0);
    EXPECT_ERROR(F.GetDerivatives(c, x, 4), "fmi2GetDerivatives");
    recover(c, 0);
    EXPECT_ERROR(F.SetTime(c, 1.0), "fmi2SetTime");
    recover(c, 0);
    EXPECT_ERROR(F.NewDiscreteStates(c, &ei), "fmi2NewDiscreteStates");
    recover(c, 0);
    EXPECT_ERROR(F.GetRealOutputDerivatives(c, &vr, 1, &order, v), "output derivatives");
    recover(c, 0);
    /* status queries */
    CHECK(F.GetStatus(c, fmi2DoStepStatus, &status) == fmi2Discard, "GetStatus");
    CHECK(F.GetRealStatus(c, fmi2LastSuccessfulTime, NULL) != fmi2OK, "GetRealStatus NULL");
    CHECK(F.GetBooleanStatus(c, fmi2Terminated, &bv) == fmi2OK && !bv, "GetBooleanStatus");
    EXPECT_OK(F.FreeFMUstate(c, &st));
    /* the error state blocks everything but reset / set state / getters / free */
    EXPECT_ERROR(F.DoStep(c, 5.0, 1e-3, fmi2True), "time");
    EXPECT_ERROR(F.DoStep(c, 0.0, 1e-3, fmi2True), "state");
    EXPECT_ERROR(F.SetReal(c, &VR_INPUTS[0], 1, v), "state");
    EXPECT_OK(F.GetReal(c, VR_STATES, 4, x));
    F.FreeInstance(c); /* free straight from the error state */

    /* model-exchange instance */
    c = instantiate(fmi2ModelExchange, "bad-me", &CALLBACKS);
    if (!c) return;
    initialise(c, &DEFAULT_SETUP, 1);
    EXPECT_ERROR(F.DoStep(c, 0.0, 1e-3, fmi2True), "fmi2DoStep");
    recover(c, 1);
    EXPECT_ERROR(F.SetContinuousStates(c, NULL, 4), "NULL");
    recover(c, 1);
    EXPECT_ERROR(F.GetDerivatives(c, NULL, 4), "NULL");
    recover(c, 1);
    EXPECT_ERROR(F.GetDerivatives(c, x, 40), "40");
    recover(c, 1);
    EXPECT_ERROR(F.GetContinuousStates(c, x, 0), "0");
    recover(c, 1);
    EXPECT_ERROR(F.GetNominalsOfContinuousStates(c, NULL, 4), "NULL");
    recover(c, 1);
    EXPECT_ERROR(F.CompletedIntegratorStep(c, fmi2True, NULL, &b2), "NULL");
    recover(c, 1);
    EXPECT_OK(F.EnterEventMode(c));
    EXPECT_ERROR(F.NewDiscreteStates(c, NULL), "NULL");
    recover(c, 1);
    EXPECT_ERROR(F.SetRealInputDerivatives(c, &VR_INPUTS[0], 1, &order, v), "fmi2SetRealInputDerivatives");
    recover(c, 1);
    EXPECT_ERROR(F.GetEventIndicators(c, x, 2), "event indicator");
    recover(c, 1);
    EXPECT_OK(F.GetEventIndicators(c, NULL, 0));
    F.FreeInstance(c);
}

/* interleaved instances (two CS with different parameters, one ME) vs. separate runs */
static void test_instances(void) {
    enum { NMAX = 120, CHUNK = 7 };
    const int N = n_steps(NMAX);
    const double h = 1e-3;
    static double sep_a[4 * NMAX], sep_b[4 * NMAX], tog_a[4 * NMAX], tog_b[4 * NMAX];
    const Setup *setups[2] = {&DEFAULT_SETUP, &OTHER_SETUP};
    double *sep[2] = {sep_a, sep_b}, *tog[2] = {tog_a, tog_b};
    for (int i = 0; i < 2; i++) {
        fmi2Component c = instantiate(fmi2CoSimulation, "separate", &CALLBACKS);
        if (!c) return;
        if (initialise(c, setups[i], 0) == 0) CHECK(cs_steps(c, 0, N, h, sep[i]) == 0, "separate");
        F.FreeInstance(c);
    }
    fmi2Component c[2], me;
    c[0] = instantiate(fmi2CoSimulation, "same-name", &CALLBACKS);
    c[1] = instantiate(fmi2CoSimulation, "same-name", &CALLBACKS_NO_ALLOC);
    me = instantiate(fmi2ModelExchange, "same-name", &CALLBACKS);
    if (c[0] && c[1] && me && initialise(c[0], setups[0], 0) == 0 &&
        initialise(c[1], setups[1], 0) == 0 && initialise(me, setups[1], 1) == 0) {
        double xm[4] = {1, 2, 3, 4}, dxm[4];
        for (int k0 = 0; k0 < N; k0 += CHUNK) {
            int n = k0 + CHUNK <= N ? CHUNK : N - k0;
            for (int i = 0; i < 2; i++)
                CHECK(cs_steps(c[i], k0, n, h, tog[i] + 4 * k0) == 0, "interleaved");
            F.SetTime(me, k0 * 0.1);
            F.SetContinuousStates(me, xm, 4);
            F.GetDerivatives(me, dxm, 4);
        }
        CHECK(memcmp(sep_a, tog_a, (size_t)(4 * N) * sizeof sep_a[0]) == 0, "instance A disturbed by others");
        CHECK(memcmp(sep_b, tog_b, (size_t)(4 * N) * sizeof sep_b[0]) == 0, "instance B disturbed by others");
        CHECK(memcmp(sep_a, sep_b, (size_t)(4 * N) * sizeof sep_a[0]) != 0, "different setups gave equal runs");
    }
    F.FreeInstance(c[0]);
    F.FreeInstance(c[1]);
    F.FreeInstance(me);

    /* many instances, each holding FMU states, freed in shuffled order */
    enum { M = 64 };
    fmi2Component many[M];
    fmi2FMUstate states[M];
    for (int i = 0; i < M; i++) {
        many[i] = F.Instantiate("many", i % 2 ? fmi2CoSimulation : fmi2ModelExchange, GUID,
                                RESOURCES, &CALLBACKS, fmi2False, fmi2False);
        CHECK(many[i] != NULL, "instance %d", i);
        states[i] = NULL;
        if (many[i]) EXPECT_OK(F.GetFMUstate(many[i], &states[i]));
    }
    unsigned seed = 12345;
    for (int i = M - 1; i > 0; i--) {
        seed = seed * 1103515245u + 12345u;
        int j = (int)((seed >> 8) % (unsigned)(i + 1));
        fmi2Component t = many[i]; many[i] = many[j]; many[j] = t;
        fmi2FMUstate s = states[i]; states[i] = states[j]; states[j] = s;
    }
    for (int i = 0; i < M; i++) {
        if (!many[i]) continue;
        EXPECT_OK(F.FreeFMUstate(many[i], &states[i]));
        F.FreeInstance(many[i]);
    }
}

/* instances driven concurrently from several threads give the sequential results */
enum { THREADS = 4, TSTEPS_MAX = 80 };

typedef struct {
    Setup setup;
    int n;
    LogState log;
    int failed;
    double out[4 * TSTEPS_MAX];
} ThreadJob;

static void *thread_main(void *arg) {
    ThreadJob *job = arg;
    const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, &job->log};
    fmi2Component c = F.Instantiate("thread", fmi2CoSimulation, GUID, RESOURCES, &cb, fmi2False, fmi2False);
    job->failed = 1;
    if (!c) return NULL;
    const Setup *s = &job->setup;
    fmi2ValueReference m1 = vr_of(&V, "m1");
    int ok = F.SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) == fmi2OK &&
             F.EnterInitializationMode(c) == fmi2OK && F.SetReal(c, VR_START, 4, s->x0) == fmi2OK &&
             F.SetReal(c, &m1, 1, &s->m1) == fmi2OK;
    if (ok && CLOSED_LOOP_MODEL) {
        fmi2ValueReference g[5] = {vr_of(&V, "Kp1"), vr_of(&V, "Kp2"), vr_of(&V, "Kd1"),
                                   vr_of(&V, "Kd2"), vr_of(&V, "gain_rate")};
        double gv[5] = {s->kp, s->kp, s->kd, s->kd, s->rate};
        ok = F.SetReal(c, g, 5, gv) == fmi2OK;
    }
    ok = ok && F.ExitInitializationMode(c) == fmi2OK && cs_steps(c, 0, job->n, 1e-3, job->out) == 0;
    job->failed = !ok || job->log.errors > 0;
    F.FreeInstance(c);
    return NULL;
}

static void test_threads(void) {
    static ThreadJob seq[THREADS], par[THREADS];
    pthread_t tid[THREADS];
    for (int i = 0; i < THREADS; i++) {
        Setup s = i % 2 ? OTHER_SETUP : DEFAULT_SETUP;
        s.x0[0] += 0.05 * i;
        memset(&seq[i], 0, sizeof seq[i]);
        seq[i].setup = s;
        seq[i].n = n_steps(TSTEPS_MAX);
        par[i] = seq[i];
        thread_main(&seq[i]);
        CHECK(!seq[i].failed, "sequential job %d failed", i);
    }
    for (int i = 0; i < THREADS; i++)
        CHECK(pthread_create(&tid[i], NULL, thread_main, &par[i]) == 0, "pthread_create");
    for (int i = 0; i < THREADS; i++) pthread_join(tid[i], NULL);
    for (int i = 0; i < THREADS; i++) {
        CHECK(!par[i].failed, "threaded job %d failed", i);
        CHECK(memcmp(seq[i].out, par[i].out, sizeof seq[i].out) == 0, "threaded job %d differs", i);
    }
}

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr, "usage: %s <library.so> <guid> <resource-uri> name=vr ...\n", argv[0]);
        return 2;
    }
    GUID = argv[2];
    RESOURCES = argv[3];
    vr_table_parse(&V, argc - 4, argv + 4);
    if (fmi2_load(&F, argv[1]) != 0) return 2;
    init_vrs();

    test_api_strings();
    test_cosimulation();
    test_model_exchange_euler();
    test_fmu_state();
    test_bad_calls();
    test_instances();
    test_threads();

    fmi2_unload(&F);
    printf("%s: %d checks, %d failures\n", CLOSED_LOOP_MODEL ? "closed loop" : "plant", checks, failures);
    return failures ? 1 : 0;
}
