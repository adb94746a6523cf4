/* Shared FMI 2.0 wrapper (model exchange and co-simulation).
 *
 * Enforces the FMI 2.0 call sequence (each function has a mask of the
 * instance states it is allowed in), validates every argument, and maps
 * value references onto the generated variable table.  The physics is in
 * each model's model.c; the integration in cosimulation.c.
 *
 * Errors: a call with a bad argument or in the wrong state returns fmi2Error,
 * logs a message naming the problem (errors are always logged; other
 * messages only when logging is on), and puts the instance in the error
 * state, from which fmi2Reset, fmi2SetFMUstate, the getters and
 * fmi2FreeInstance still work, so nothing computed is lost.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"
#include "model_variable_table.h"

#define ALL_STATES                                                                           \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME |       \
     STATE_STEP_COMPLETE | STATE_STEP_FAILED | STATE_TERMINATED | STATE_ERROR)
#define MASK_GET_VALUES                                                                      \
    (STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME | STATE_STEP_COMPLETE |      \
     STATE_STEP_FAILED | STATE_TERMINATED | STATE_ERROR)
#define MASK_SET_VALUES                                                                      \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME |       \
     STATE_STEP_COMPLETE)
#define MASK_FMU_STATE ALL_STATES
#define MASK_ME_GET (STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME | STATE_TERMINATED | STATE_ERROR)

/* tolerance on currentCommunicationPoint vs. the FMU's time (relative to max(1,|t|)) */
#define TIME_MATCH_TOLERANCE 1e-9

/* ------------------------------------------------------------------ logging */

static void log_message(const ModelInstance *inst, fmi2Status status, const char *category,
                        const char *fmt, ...) {
    if (!inst || !inst->callbacks.logger) return;
    if (status == fmi2OK && !inst->logging_on) return;
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    /* the logger formats with printf rules: pass the text as an argument */
    inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->instance_name, status,
                           category, "%s", buf);
}

/* Log an error and enter the error state. */
static fmi2Status fail(ModelInstance *inst, const char *fn, const char *fmt, ...) {
    char buf[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    log_message(inst, fmi2Error, "logStatusError", "%s: %s", fn, buf);
    inst->d.state = STATE_ERROR;
    return fmi2Error;
}

static const char *state_name(InstanceState s) {
    switch (s) {
    case STATE_INSTANTIATED: return "instantiated";
    case STATE_INITIALIZATION: return "initialization mode";
    case STATE_EVENT: return "event mode";
    case STATE_CONTINUOUS_TIME: return "continuous-time mode";
    case STATE_STEP_COMPLETE: return "step complete";
    case STATE_STEP_FAILED: return "step failed";
    case STATE_TERMINATED: return "terminated";
    case STATE_ERROR: return "error";
    }
    return "unknown";
}

/* Check the instance pointer and that fn is allowed in its current state. */
#define BEGIN(fn, mask)                                                                      \
    ModelInstance *inst = (ModelInstance *)c;                                                \
    if (!inst) return fmi2Error;                                                             \
    if (!(inst->d.state & (mask)))                                                           \
        return fail(inst, fn, "not allowed in state '%s'", state_name(inst->d.state));       \
    log_message(inst, fmi2OK, "logAll", "%s", fn)

#define NEED_TYPE(fn, t)                                                                     \
    if (inst->type != (t))                                                                   \
        return fail(inst, fn, "only available in %s",                                        \
                    (t) == fmi2ModelExchange ? "model exchange" : "co-simulation")

#define NEED_ARRAY(fn, ptr, n)                                                               \
    if ((n) > 0 && !(ptr)) return fail(inst, fn, "argument '" #ptr "' is NULL")

/* ------------------------------------------------------------- model state */

static void set_defaults(ModelInstance *inst) {
    memset(&inst->d, 0, sizeof inst->d);
    for (int i = 0; i < NUM_REALS; i++) inst->d.r[i] = REAL_VARIABLES[i].start;
    inst->d.state = STATE_INSTANTIATED;
}

/* States come from their start parameters until initialisation is over. */
static int states_follow_start_values(const ModelInstance *inst) {
    return inst->d.state & (STATE_INSTANTIATED | STATE_INITIALIZATION);
}

/* Recompute everything calculated: states (during initialisation), derivatives
 * and algebraic outputs at the current time. */
static void update_calculated(ModelInstance *inst) {
    double *r = inst->d.r;
    if (states_follow_start_values(inst))
        for (int i = 0; i < NUM_STATES; i++) r[STATE_VRS[i]] = r[STATE_START_VRS[i]];
    double x[NUM_STATES], dx[NUM_STATES], u[NUM_INPUTS], y[N_ALG_ARRAY];
    instance_get_states(inst, x);
    instance_inputs_at(inst, inst->d.time, u, NULL);
    model_derivatives(r, inst->d.time, x, u, dx);
    for (int i = 0; i < NUM_STATES; i++) r[DERIVATIVE_VRS[i]] = dx[i];
    if (NUM_ALGEBRAIC_OUTPUTS > 0) {
        model_outputs(r, inst->d.time, x, u, y);
        for (int i = 0; i < NUM_ALGEBRAIC_OUTPUTS; i++) r[ALGEBRAIC_OUTPUT_VRS[i]] = y[i];
    }
}

static int input_index(fmi2ValueReference vr) {
    for (int k = 0; k < NUM_INPUTS; k++)
        if (INPUT_VRS[k] == vr) return k;
    return -1;
}

static int state_index(fmi2ValueReference vr) {
    for (int k = 0; k < NUM_STATES; k++)
        if (STATE_VRS[k] == vr) return k;
    return -1;
}

/* May variable info be set in the instance's current state (FMI 2.0, 2.2.7)? */
static const char *set_rule_violation(const ModelInstance *inst, const VariableInfo *info) {
    InstanceState s = inst->d.state;
    if (info->calculated || info->causality == CAUSALITY_LOCAL || info->causality == CAUSALITY_OUTPUT)
        return "is calculated by the FMU and cannot be set";
    if (info->causality == CAUSALITY_PARAMETER && info->variability == VARIABILITY_FIXED &&
        !(s & (STATE_INSTANTIATED | STATE_INITIALIZATION)))
        return "is a fixed parameter and can only be set before initialisation ends";
    if (info->causality == CAUSALITY_PARAMETER && info->variability == VARIABILITY_TUNABLE &&
        !(s & (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_EVENT | STATE_STEP_COMPLETE)))
        return "is a tunable parameter and cannot be set in this state";
    return NULL;
}

/* ------------------------------------------------------------ instantiation */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    ModelInstance tmp;
    memset(&tmp, 0, sizeof tmp);
    if (functions) tmp.callbacks = *functions;
    tmp.instance_name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !*instanceName) {
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_message(&tmp, fmi2Error, "logStatusError",
                    "fmi2Instantiate: GUID '%s' does not match this FMU's '%s'",
                    fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: unknown FMU type %d",
                    (int)fmuType);
        return NULL;
    }
    ModelInstance *inst = calloc(1, sizeof *inst);
    char *name = inst ? malloc(strlen(instanceName) + 1) : NULL;
    if (!inst || !name) {
        free(inst);
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(name, instanceName);
    inst->instance_name = name;
    inst->callbacks = tmp.callbacks;
    inst->type = fmuType;
    inst->logging_on = loggingOn ? 1 : 0;
    set_defaults(inst);
    log_message(inst, fmi2OK, "logAll", "fmi2Instantiate: %s (%s)", MODEL_NAME,
                fmuType == fmi2CoSimulation ? "co-simulation" : "model exchange");
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!inst) return;
    free(inst->instance_name);
    free(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ALL_STATES);
    NEED_ARRAY("fmi2SetDebugLogging", categories, nCategories);
    static const char *known[] = {"logStatusError", "logStatusWarning", "logAll"};
    for (size_t i = 0; i < nCategories; i++) {
        int ok = 0;
        for (size_t k = 0; k < sizeof known / sizeof known[0]; k++)
            if (categories[i] && strcmp(categories[i], known[k]) == 0) ok = 1;
        if (!ok)
            return fail(inst, "fmi2SetDebugLogging", "unknown log category '%s'",
                        categories[i] ? categories[i] : "(null)");
    }
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", STATE_INSTANTIATED);
    if (!isfinite(startTime))
        return fail(inst, "fmi2SetupExperiment", "start time %g is not finite", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(inst, "fmi2SetupExperiment", "stop time %g is before start time %g", stopTime,
                    startTime);
    if (toleranceDefined) {
        if (!(tolerance > 0 && tolerance <= 1e-2))
            return fail(inst, "fmi2SetupExperiment", "tolerance %g is outside (0, 1e-2]", tolerance);
        /* below 1e-14 the integrator would chase round-off */
        inst->d.tolerance = fmax(tolerance, 1e-14);
    }
    inst->d.time = startTime;
    for (int k = 0; k < NUM_INPUTS; k++) inst->d.input_anchor_time[k] = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", STATE_INSTANTIATED);
    inst->d.state = STATE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", STATE_INITIALIZATION);
    char msg[200];
    const char *problem = model_check_parameters(inst->d.r, msg, sizeof msg);
    if (problem) return fail(inst, "fmi2ExitInitializationMode", "%s", problem);
    update_calculated(inst); /* states take their start values */
    inst->d.state = inst->type == fmi2CoSimulation ? STATE_STEP_COMPLETE : STATE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", STATE_EVENT | STATE_CONTINUOUS_TIME | STATE_STEP_COMPLETE | STATE_STEP_FAILED);
    inst->d.state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ALL_STATES);
    set_defaults(inst);
    return fmi2OK;
}

/* ------------------------------------------------------------ get and set */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    BEGIN("fmi2GetReal", MASK_GET_VALUES);
    NEED_ARRAY("fmi2GetReal", vr, nvr);
    NEED_ARRAY("fmi2GetReal", value, nvr);
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= NUM_REALS) return fail(inst, "fmi2GetReal", "unknown value reference %u", vr[i]);
    update_calculated(inst);
    for (size_t i = 0; i < nvr; i++) value[i] = inst->d.r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", MASK_SET_VALUES);
    NEED_ARRAY("fmi2SetReal", vr, nvr);
    NEED_ARRAY("fmi2SetReal", value, nvr);
    /* validate everything first, so a rejected call changes nothing */
    double trial[NUM_REALS];
    memcpy(trial, inst->d.r, sizeof trial);
    int parameters_changed = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NUM_REALS) return fail(inst, "fmi2SetReal", "unknown value reference %u", vr[i]);
        const VariableInfo *info = &REAL_VARIABLES[vr[i]];
        const char *why = set_rule_violation(inst, info);
        if (why) return fail(inst, "fmi2SetReal", "variable %s %s", info->name, why);
        if (!isfinite(value[i]))
            return fail(inst, "fmi2SetReal", "value %g for %s is not finite", value[i], info->name);
        if (value[i] < info->min || value[i] > info->max)
            return fail(inst, "fmi2SetReal", "value %g for %s is outside [%g, %g]", value[i],
                        info->name, info->min, info->max);
        trial[vr[i]] = value[i];
        if (info->causality == CAUSALITY_PARAMETER) parameters_changed = 1;
    }
    if (parameters_changed) {
        char msg[200];
        const char *problem = model_check_parameters(trial, msg, sizeof msg);
        if (problem) return fail(inst, "fmi2SetReal", "%s", problem);
    }
    for (size_t i = 0; i < nvr; i++) {
        inst->d.r[vr[i]] = value[i];
        int k = input_index(vr[i]);
        /* A value set at a new time starts a new polynomial (derivatives zero until
         * set); at the same time it keeps the derivatives already given there, so
         * values and derivatives may be set in either order (FMI 2.0, 4.2.1). */
        if (k >= 0 && inst->d.input_anchor_time[k] != inst->d.time) {
            inst->d.input_anchor_time[k] = inst->d.time;
            memset(inst->d.input_derivatives[k], 0, sizeof inst->d.input_derivatives[k]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN("fmi2GetInteger", MASK_GET_VALUES);
    NEED_ARRAY("fmi2GetInteger", vr, nvr);
    NEED_ARRAY("fmi2GetInteger", value, nvr);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NUM_INTEGERS)
            return fail(inst, "fmi2GetInteger", "unknown value reference %u", vr[i]);
        value[i] = inst->d.integers[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    BEGIN("fmi2SetInteger", MASK_SET_VALUES);
    NEED_ARRAY("fmi2SetInteger", vr, nvr);
    (void)value;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NUM_INTEGERS)
            return fail(inst, "fmi2SetInteger", "unknown value reference %u", vr[i]);
        return fail(inst, "fmi2SetInteger", "variable %s is calculated by the FMU and cannot be set",
                    INTEGER_VARIABLE_NAMES[vr[i]]);
    }
    return fmi2OK;
}

/* this FMU has no Boolean or String variables: any value reference is unknown */
static fmi2Status no_such_variables(ModelInstance *inst, const char *fn, const fmi2ValueReference vr[],
                                    size_t nvr) {
    if (nvr > 0) return fail(inst, fn, "unknown value reference %u", vr ? vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    BEGIN("fmi2GetBoolean", MASK_GET_VALUES);
    (void)value;
    return no_such_variables(inst, "fmi2GetBoolean", vr, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    BEGIN("fmi2SetBoolean", MASK_SET_VALUES);
    (void)value;
    return no_such_variables(inst, "fmi2SetBoolean", vr, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN("fmi2GetString", MASK_GET_VALUES);
    (void)value;
    return no_such_variables(inst, "fmi2GetString", vr, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN("fmi2SetString", MASK_SET_VALUES);
    (void)value;
    return no_such_variables(inst, "fmi2SetString", vr, nvr);
}

/* ------------------------------------------------------------ FMU state */

#define STATE_MAGIC 0x49574950u /* "IWIP" */

typedef struct {
    unsigned magic;
    unsigned size;
    int fmu_type; /* fmi2ModelExchange or fmi2CoSimulation: states do not cross over */
    char guid[40];
} SerializedHeader;

/* An FMU state is the ModelData of an instance of the same interface type. */
typedef struct {
    fmi2Type type;
    ModelData d;
} SavedState;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2GetFMUstate", MASK_FMU_STATE);
    if (!FMUstate) return fail(inst, "fmi2GetFMUstate", "argument 'FMUstate' is NULL");
    SavedState *s = *FMUstate ? (SavedState *)*FMUstate : malloc(sizeof *s);
    if (!s) return fail(inst, "fmi2GetFMUstate", "out of memory");
    s->type = inst->type;
    s->d = inst->d;
    *FMUstate = s;
    return fmi2OK;
}

static const char *type_name(fmi2Type t) {
    return t == fmi2CoSimulation ? "co-simulation" : "model exchange";
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN("fmi2SetFMUstate", MASK_FMU_STATE);
    if (!FMUstate) return fail(inst, "fmi2SetFMUstate", "argument 'FMUstate' is NULL");
    const SavedState *s = (const SavedState *)FMUstate;
    if (s->type != inst->type)
        return fail(inst, "fmi2SetFMUstate", "the FMU state is from a %s instance, this one is %s",
                    type_name(s->type), type_name(inst->type));
    inst->d = s->d;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", MASK_FMU_STATE);
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", MASK_FMU_STATE);
    if (!FMUstate || !size)
        return fail(inst, "fmi2SerializedFMUstateSize", "NULL FMU state or size argument");
    *size = sizeof(SerializedHeader) + sizeof(ModelData);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", MASK_FMU_STATE);
    if (!FMUstate || !serializedState)
        return fail(inst, "fmi2SerializeFMUstate", "NULL FMU state or buffer");
    if (size < sizeof(SerializedHeader) + sizeof(ModelData))
        return fail(inst, "fmi2SerializeFMUstate", "buffer of %zu bytes is too small (need %zu)", size,
                    sizeof(SerializedHeader) + sizeof(ModelData));
    SerializedHeader h;
    memset(&h, 0, sizeof h);
    const SavedState *s = (const SavedState *)FMUstate;
    h.magic = STATE_MAGIC;
    h.size = (unsigned)sizeof(ModelData);
    h.fmu_type = (int)s->type;
    strncpy(h.guid, MODEL_GUID, sizeof h.guid - 1);
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, &s->d, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    BEGIN("fmi2DeSerializeFMUstate", MASK_FMU_STATE);
    if (!serializedState || !FMUstate)
        return fail(inst, "fmi2DeSerializeFMUstate", "NULL buffer or FMU state argument");
    SerializedHeader h;
    if (size != sizeof h + sizeof(ModelData))
        return fail(inst, "fmi2DeSerializeFMUstate", "serialized state has %zu bytes, expected %zu", size,
                    sizeof h + sizeof(ModelData));
    memcpy(&h, serializedState, sizeof h);
    if (h.magic != STATE_MAGIC || h.size != sizeof(ModelData) ||
        strncmp(h.guid, MODEL_GUID, sizeof h.guid) != 0)
        return fail(inst, "fmi2DeSerializeFMUstate", "serialized state is not from this FMU (%s)",
                    MODEL_NAME);
    ModelData d;
    memcpy(&d, serializedState + sizeof h, sizeof d);
    int corrupt = !(d.state & ALL_STATES) || (d.state & (d.state - 1)) || !isfinite(d.time) ||
                  !isfinite(d.tolerance) || !isfinite(d.integrator.h_next);
    for (int i = 0; i < NUM_REALS; i++) corrupt |= !isfinite(d.r[i]);
    for (int k = 0; k < NUM_INPUTS; k++) {
        corrupt |= !isfinite(d.input_anchor_time[k]);
        for (int n = 0; n < MAX_INPUT_DERIVATIVE_ORDER; n++) corrupt |= !isfinite(d.input_derivatives[k][n]);
    }
    if (corrupt) return fail(inst, "fmi2DeSerializeFMUstate", "serialized state is corrupt");
    if (h.fmu_type != (int)inst->type)
        return fail(inst, "fmi2DeSerializeFMUstate", "the serialized state is from a %s instance, this one is %s",
                    type_name((fmi2Type)h.fmu_type), type_name(inst->type));
    SavedState *s = *FMUstate ? (SavedState *)*FMUstate : malloc(sizeof *s);
    if (!s) return fail(inst, "fmi2DeSerializeFMUstate", "out of memory");
    s->type = inst->type;
    s->d = d;
    *FMUstate = s;
    return fmi2OK;
}

/* ------------------------------------------------------ directional derivatives */

/* Row of the Jacobian of unknown vr w.r.t. (states, inputs); -1 if vr is no unknown. */
static int jacobian_row(const ModelInstance *inst, fmi2ValueReference vr, double row[NUM_STATES + NUM_INPUTS]) {
    const double *r = inst->d.r;
    double x[NUM_STATES], u[NUM_INPUTS];
    instance_get_states(inst, x);
    instance_inputs_at(inst, inst->d.time, u, NULL);
    memset(row, 0, sizeof(double) * (NUM_STATES + NUM_INPUTS));
    for (int i = 0; i < NUM_STATES; i++) {
        if (DERIVATIVE_VRS[i] == vr) {
            double dfdx[NUM_STATES * NUM_STATES], dfdu[NUM_STATES * NUM_INPUTS], dfdt[NUM_STATES];
            model_jacobian(r, inst->d.time, x, u, dfdx, dfdu, dfdt);
            memcpy(row, dfdx + i * NUM_STATES, sizeof(double) * NUM_STATES);
            memcpy(row + NUM_STATES, dfdu + i * NUM_INPUTS, sizeof(double) * NUM_INPUTS);
            return 0;
        }
        if (STATE_VRS[i] == vr) { /* a state that is an output */
            row[i] = 1.0;
            return 0;
        }
    }
#if NUM_ALGEBRAIC_OUTPUTS > 0
    for (int j = 0; j < NUM_ALGEBRAIC_OUTPUTS; j++) {
        if (ALGEBRAIC_OUTPUT_VRS[j] == vr) {
            double dydx[N_ALG_ARRAY * NUM_STATES], dydu[N_ALG_ARRAY * NUM_INPUTS];
            model_output_jacobian(r, inst->d.time, x, u, dydx, dydu);
            memcpy(row, dydx + j * NUM_STATES, sizeof(double) * NUM_STATES);
            memcpy(row + NUM_STATES, dydu + j * NUM_INPUTS, sizeof(double) * NUM_INPUTS);
            return 0;
        }
    }
#endif
    return -1;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    /* not in initialization mode: the initial unknowns depend on parameters, which
     * are no knowns of this Jacobian (states and inputs only) */
    BEGIN("fmi2GetDirectionalDerivative", MASK_GET_VALUES & ~STATE_INITIALIZATION);
    NEED_ARRAY("fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown);
    NEED_ARRAY("fmi2GetDirectionalDerivative", dvUnknown, nUnknown);
    NEED_ARRAY("fmi2GetDirectionalDerivative", vKnown_ref, nKnown);
    NEED_ARRAY("fmi2GetDirectionalDerivative", dvKnown, nKnown);
    int cols[NUM_STATES + NUM_INPUTS + 1];
    if (nKnown > NUM_STATES + NUM_INPUTS)
        return fail(inst, "fmi2GetDirectionalDerivative", "%zu knowns, at most %d exist", nKnown,
                    NUM_STATES + NUM_INPUTS);
    for (size_t k = 0; k < nKnown; k++) {
        int s = state_index(vKnown_ref[k]), in = input_index(vKnown_ref[k]);
        if (s < 0 && in < 0)
            return fail(inst, "fmi2GetDirectionalDerivative",
                        "value reference %u is not a state or an input (no known)", vKnown_ref[k]);
        if (!isfinite(dvKnown[k]))
            return fail(inst, "fmi2GetDirectionalDerivative", "seed %g is not finite", dvKnown[k]);
        cols[k] = s >= 0 ? s : NUM_STATES + in;
    }
    update_calculated(inst);
    double row[NUM_STATES + NUM_INPUTS];
    for (size_t i = 0; i < nUnknown; i++) {
        if (jacobian_row(inst, vUnknown_ref[i], row) < 0)
            return fail(inst, "fmi2GetDirectionalDerivative",
                        "value reference %u is not a derivative or an output (no unknown)",
                        vUnknown_ref[i]);
        double sum = 0.0;
        for (size_t k = 0; k < nKnown; k++) sum += row[cols[k]] * dvKnown[k];
        dvUnknown[i] = sum;
    }
    return fmi2OK;
}

/* ---------------------------------------------------------- model exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN("fmi2EnterEventMode", STATE_EVENT | STATE_CONTINUOUS_TIME);
    NEED_TYPE("fmi2EnterEventMode", fmi2ModelExchange);
    inst->d.state = STATE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    BEGIN("fmi2NewDiscreteStates", STATE_EVENT);
    NEED_TYPE("fmi2NewDiscreteStates", fmi2ModelExchange);
    if (!eventInfo) return fail(inst, "fmi2NewDiscreteStates", "argument 'eventInfo' is NULL");
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN("fmi2EnterContinuousTimeMode", STATE_EVENT);
    NEED_TYPE("fmi2EnterContinuousTimeMode", fmi2ModelExchange);
    inst->d.state = STATE_CONTINUOUS_TIME;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    BEGIN("fmi2CompletedIntegratorStep", STATE_CONTINUOUS_TIME);
    NEED_TYPE("fmi2CompletedIntegratorStep", fmi2ModelExchange);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        return fail(inst, "fmi2CompletedIntegratorStep", "NULL output argument");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN("fmi2SetTime", STATE_EVENT | STATE_CONTINUOUS_TIME);
    NEED_TYPE("fmi2SetTime", fmi2ModelExchange);
    if (!isfinite(time)) return fail(inst, "fmi2SetTime", "time %g is not finite", time);
    inst->d.time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN("fmi2SetContinuousStates", STATE_CONTINUOUS_TIME);
    NEED_TYPE("fmi2SetContinuousStates", fmi2ModelExchange);
    if (nx != NUM_STATES)
        return fail(inst, "fmi2SetContinuousStates", "got %zu states, the model has %d", nx, NUM_STATES);
    NEED_ARRAY("fmi2SetContinuousStates", x, nx);
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fail(inst, "fmi2SetContinuousStates", "state %s = %g is not finite",
                        REAL_VARIABLES[STATE_VRS[i]].name, x[i]);
    for (size_t i = 0; i < nx; i++) inst->d.r[STATE_VRS[i]] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN("fmi2GetDerivatives", MASK_ME_GET);
    NEED_TYPE("fmi2GetDerivatives", fmi2ModelExchange);
    if (nx != NUM_STATES)
        return fail(inst, "fmi2GetDerivatives", "asked for %zu derivatives, the model has %d", nx, NUM_STATES);
    NEED_ARRAY("fmi2GetDerivatives", derivatives, nx);
    update_calculated(inst);
    for (size_t i = 0; i < nx; i++) derivatives[i] = inst->d.r[DERIVATIVE_VRS[i]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN("fmi2GetEventIndicators", MASK_ME_GET);
    NEED_TYPE("fmi2GetEventIndicators", fmi2ModelExchange);
    (void)eventIndicators;
    if (ni != 0) return fail(inst, "fmi2GetEventIndicators", "asked for %zu event indicators, the model has 0", ni);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN("fmi2GetContinuousStates", MASK_ME_GET);
    NEED_TYPE("fmi2GetContinuousStates", fmi2ModelExchange);
    if (nx != NUM_STATES)
        return fail(inst, "fmi2GetContinuousStates", "asked for %zu states, the model has %d", nx, NUM_STATES);
    NEED_ARRAY("fmi2GetContinuousStates", x, nx);
    update_calculated(inst);
    instance_get_states(inst, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN("fmi2GetNominalsOfContinuousStates", ALL_STATES);
    NEED_TYPE("fmi2GetNominalsOfContinuousStates", fmi2ModelExchange);
    if (nx != NUM_STATES)
        return fail(inst, "fmi2GetNominalsOfContinuousStates", "asked for %zu nominals, the model has %d", nx,
                    NUM_STATES);
    NEED_ARRAY("fmi2GetNominalsOfContinuousStates", x_nominal, nx);
    for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ----------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives", STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE);
    NEED_TYPE("fmi2SetRealInputDerivatives", fmi2CoSimulation);
    NEED_ARRAY("fmi2SetRealInputDerivatives", vr, nvr);
    NEED_ARRAY("fmi2SetRealInputDerivatives", order, nvr);
    NEED_ARRAY("fmi2SetRealInputDerivatives", value, nvr);
    for (size_t i = 0; i < nvr; i++) {
        if (input_index(vr[i]) < 0)
            return fail(inst, "fmi2SetRealInputDerivatives", "value reference %u is not an input", vr[i]);
        if (order[i] < 1 || order[i] > MAX_INPUT_DERIVATIVE_ORDER)
            return fail(inst, "fmi2SetRealInputDerivatives", "derivative order %d of %s is outside 1..%d",
                        (int)order[i], REAL_VARIABLES[vr[i]].name, MAX_INPUT_DERIVATIVE_ORDER);
        if (!isfinite(value[i]))
            return fail(inst, "fmi2SetRealInputDerivatives", "derivative %g of %s is not finite", value[i],
                        REAL_VARIABLES[vr[i]].name);
    }
    for (size_t i = 0; i < nvr; i++) {
        int k = input_index(vr[i]);
        /* derivatives are those at the current time: re-anchor the polynomial there */
        if (inst->d.input_anchor_time[k] != inst->d.time) {
            double u[NUM_INPUTS];
            instance_inputs_at(inst, inst->d.time, u, NULL);
            inst->d.r[vr[i]] = u[k];
            memset(inst->d.input_derivatives[k], 0, sizeof inst->d.input_derivatives[k]);
            inst->d.input_anchor_time[k] = inst->d.time;
        }
        inst->d.input_derivatives[k][order[i] - 1] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetRealOutputDerivatives", fmi2CoSimulation);
    (void)vr; (void)order; (void)value;
    if (nvr > 0)
        return fail(inst, "fmi2GetRealOutputDerivatives", "output derivatives are not provided "
                    "(maxOutputDerivativeOrder = 0)");
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN("fmi2DoStep", STATE_STEP_COMPLETE);
    NEED_TYPE("fmi2DoStep", fmi2CoSimulation);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!isfinite(currentCommunicationPoint))
        return fail(inst, "fmi2DoStep", "communication point %g is not finite", currentCommunicationPoint);
    if (!(communicationStepSize > 0) || !isfinite(communicationStepSize))
        return fail(inst, "fmi2DoStep", "communication step size %g must be positive and finite",
                    communicationStepSize);
    double t = inst->d.time;
    if (fabs(currentCommunicationPoint - t) > TIME_MATCH_TOLERANCE * fmax(1.0, fabs(t)))
        return fail(inst, "fmi2DoStep", "step starts at %.17g but the FMU is at time %.17g",
                    currentCommunicationPoint, t);
    double t_end = currentCommunicationPoint + communicationStepSize;
    char msg[200] = "";
    if (cosim_integrate(inst, t_end, msg, sizeof msg) != 0) {
        /* keep the last good point readable (fmi2GetReal works in the error state) */
        return fail(inst, "fmi2DoStep", "%s", msg);
    }
    inst->d.time = t_end; /* exactly the requested point */
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", ALL_STATES);
    return fail(inst, "fmi2CancelStep", "fmi2DoStep is synchronous: there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetStatus", fmi2CoSimulation);
    (void)s; (void)value;
    return fmi2Discard; /* only defined for asynchronous steps */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetRealStatus", fmi2CoSimulation);
    if (s != fmi2LastSuccessfulTime || !value) return fmi2Discard;
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetIntegerStatus", fmi2CoSimulation);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetBooleanStatus", fmi2CoSimulation);
    if (s != fmi2Terminated || !value) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN("fmi2GetStringStatus", MASK_GET_VALUES);
    NEED_TYPE("fmi2GetStringStatus", fmi2CoSimulation);
    (void)s; (void)value;
    return fmi2Discard;
}
