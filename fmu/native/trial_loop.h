/* The native trial loop's interface (loaded from Python with ctypes: ilc/master/native.py). */
#ifndef ILC_TRIAL_LOOP_H
#define ILC_TRIAL_LOOP_H

#include <stddef.h>

/* bumped whenever a signature or a structure below changes (2: previous_gain appended to
 * IlcSampledController; a version-1 library reads the structure's first fields only) */
#define ILC_TRIAL_LOOP_VERSION 2
/* most inputs and measured outputs of the sampled controller */
#define ILC_MAX_CHANNELS 16

/* which exchange failed */
enum {
    ILC_FAILED_NOWHERE = 0,
    ILC_FAILED_ARGUMENTS = 1, /* a missing function pointer or an invalid controller */
    ILC_FAILED_START = 2,     /* setting the inputs / reading the outputs at t = 0 */
    ILC_FAILED_STEP = 3,      /* fmi2DoStep (sampled loop: any call of that step) */
    ILC_FAILED_EXCHANGE = 4,  /* setting inputs / getting outputs after a step */
    ILC_FAILED_READ = 5       /* reading the outputs at t = 0 (sampled loop) */
};

typedef struct {
    int status; /* the OR-ed FMI status of the failing step, fmi2OK when none */
    int where;  /* ILC_FAILED_* */
    long step;  /* the step index, -1 before the first step */
} IlcTrialFailure;

/* A linear sampled controller
 *     c_k = weight(t_i) sum_j gain[k][j] (reference_j - measured_j)
 *           - sum_l previous_gain[k][l] c'_l,
 * c' its output of the previous controller sample (0 before the first), computed every
 * `period` communication steps, held in between (zero-order hold), and applied one controller
 * sample later when `delay` is 1 (0 before the first computation). */
typedef struct {
    size_t n_measured;       /* the first n_measured outputs are fed back */
    const double *gain;      /* n_in x n_measured, row-major */
    const double *weight;    /* one per node */
    const double *reference; /* nodes x n_measured */
    const double *quantum;   /* n_measured quantisation steps (0: none), or NULL */
    const double *noise;     /* nodes x n_measured measurement noise, or NULL */
    int period;              /* communication steps per controller sample, >= 1 */
    int delay;               /* 0 or 1 controller samples */
    const double *previous_gain; /* n_in x n_in, row-major, or NULL (none; since version 2) */
} IlcSampledController;

int ilc_trial_loop_version(void);

/* Inputs known in advance: values (nodes x n_in) and derivatives (nodes x n_der) each step. */
int ilc_trial_open(void *const functions[4], void *component, size_t n_steps,
                   const double *t, double h,
                   const unsigned int *vr_in, size_t n_in, const double *values,
                   const unsigned int *vr_der, const int *order, size_t n_der,
                   const double *derivatives,
                   const unsigned int *vr_out, size_t n_out, double *outputs,
                   IlcTrialFailure *failure);

/* Inputs = base + the sampled controller's held output, written into values (nodes x n_in). */
int ilc_trial_sampled(void *const functions[4], void *component, size_t n_steps,
                      const double *t, double h,
                      const unsigned int *vr_in, size_t n_in, double *values,
                      const double *base,
                      const unsigned int *vr_der, const int *order, size_t n_der,
                      const double *derivatives,
                      const unsigned int *vr_out, size_t n_out, double *outputs,
                      const IlcSampledController *controller, IlcTrialFailure *failure);

/* The derivatives of ilc.fmi.interpolation.input_polynomials(u, h, order) (u: rows x cols),
 * written with row stride ld into du and d2u; db, dc: the stencil's divisors (order 1: h, 1;
 * order 2: 2h, h^2; order 0: 1, 1).  -1 for invalid sizes or order. */
int ilc_input_polynomials(const double *u, size_t rows, size_t cols, double h, int order,
                          double db, double dc, double *du, double *d2u, size_t ld);

#endif
