/* The FMU instance shared by the FMI wrapper and the co-simulation layer. */
#ifndef INSTANCE_H
#define INSTANCE_H

#include "fmi2Functions.h"
#include "config.h"
#include "model.h"
#include "rosenbrock.h"
#include "variable_info.h"

/* FMI 2.0 instance states, as bits so a function's allowed states are a mask */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION = 1 << 1,
    STATE_EVENT = 1 << 2,            /* model exchange */
    STATE_CONTINUOUS_TIME = 1 << 3,  /* model exchange */
    STATE_STEP_COMPLETE = 1 << 4,    /* co-simulation */
    STATE_STEP_FAILED = 1 << 5,
    STATE_TERMINATED = 1 << 6,
    STATE_ERROR = 1 << 7,
} InstanceState;

/* Everything that determines the instance's future: an FMU state is a copy of
 * this struct, so continuing from a restored state is bitwise identical. */
typedef struct {
    double r[NUM_REALS];
    int integers[NUM_INTEGERS];
    double time;
    /* each input is a Taylor polynomial anchored at the time it was set */
    double input_anchor_time[NUM_INPUTS];
    double input_derivatives[NUM_INPUTS][MAX_INPUT_DERIVATIVE_ORDER];
    double tolerance;       /* from fmi2SetupExperiment; 0 = use rel_tolerance */
    RosMemory integrator;
    InstanceState state;
} ModelData;

typedef struct {
    ModelData d;
    fmi2Type type;
    char *instance_name;
    fmi2CallbackFunctions callbacks;
    int logging_on;
} ModelInstance;

/* the generated variable table (model_variable_table.h, compiled once in fmi2_wrapper.c) */
extern const VariableInfo REAL_VARIABLES[NUM_REALS];
extern const char *const INTEGER_VARIABLE_NAMES[NUM_INTEGERS];
extern const fmi2ValueReference STATE_VRS[], STATE_START_VRS[], DERIVATIVE_VRS[], INPUT_VRS[],
    ALGEBRAIC_OUTPUT_VRS[];

/* input vector u at time t (evaluates each input's polynomial) */
void instance_inputs_at(const ModelInstance *inst, double t, double *u, double *du_dt);

/* state vector x from r */
void instance_get_states(const ModelInstance *inst, double *x);

/* co-simulation: integrate from the current time to t_end; 0 on success,
 * else -1 with a message in msg */
int cosim_integrate(ModelInstance *inst, double t_end, char *msg, size_t msg_len);

#endif
