/* The seam between a model file and the generic FMI glue (fmi2_glue.c).
 *
 * In the manner of the FMI Reference FMUs: the model file holds only the equations (one
 * calculate_values behind a dirty flag, initialize, do_step); the glue, driven by the
 * variable table the build writes from fmu_src/contract.py (config.h), holds the state
 * machine, the checks of calls and values, logging and the FMI functions.
 */
#ifndef MODEL_H
#define MODEL_H
#include "visibility.h"

#include <stddef.h>

#include "config.h" /* written by the build: variables, GUID, the model's data header */
#include MODEL_DATA_HEADER
INTERNAL_BEGIN

/* Statuses, numbered as fmi2Status and fmi3Status */
typedef enum { OK = 0, Warning = 1, Discard = 2, Error = 3, Fatal = 4 } Status;

/* States of the FMI co-simulation state machine, as bits for the allowed-state masks */
typedef enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete = 1 << 3,
    StepFailed = 1 << 4,
    Terminated = 1 << 5,
    ErrorState = 1 << 6,
    FatalState = 1 << 7,
    EventMode = 1 << 8,         /* Model Exchange */
    ContinuousTimeMode = 1 << 9 /* Model Exchange */
} ModelState;

/* One variable of the table in config.h */
#define VAR_HAS_MIN 1u     /* min applies */
#define VAR_HAS_MAX 2u     /* max applies */
#define VAR_MIN_STRICT 4u  /* the value must be above min, not equal to it */
#define VAR_ALLOW_INF 8u   /* +inf is valid */
#define VAR_CHECKED 16u    /* the value is checked (bound or codes) */
#define VAR_CODES 32u      /* an Integer whose valid values are the codes min..max */
typedef struct {
    const char *name;
    char type;        /* 'R' Real, 'I' Integer, 'B' Boolean */
    char causality;   /* 'p' parameter, 'i' input, 'o' output */
    char variability; /* 'f' fixed, 't' tunable, 'c' continuous, 'd' discrete */
    double start, min, max;
    unsigned flags;
    const char *unit; /* "" for none */
    const char *codes; /* "1 = ..., 2 = ..." for VAR_CODES */
} VarInfo;

extern const VarInfo VARS[N_VARS]; /* from VAR_TABLE of config.h, in the glue */

typedef void (*LogFunction)(void *env, const char *instance, Status status, const char *category,
                            const char *message);

typedef struct ModelInstance {
    double r[N_VARS]; /* Real variables by value reference */
    int i[N_VARS];    /* Integer and Boolean variables by value reference */
    double time;      /* s, the current communication point */
    ModelState state;
    int dirty;        /* an input, parameter or the time changed since calculate_values */
    int last_step;    /* Status of the last fmi2DoStep */
    int model_exchange; /* instantiated for Model Exchange (else co-simulation) */
    unsigned log_enabled; /* bit k: category k of LOG_CATEGORY enabled */
    char *name;
    LogFunction logger;
    void *env;
    void *states;     /* the FMU states taken of this instance, a list (glue.c) */
    void *retired;    /* states freed while the host kept their address (glue.c) */
    ModelData data;
} ModelInstance;

/* ---- provided by the glue ---------------------------------------------------------------- */
extern const char GLUE_PREFIX[]; /* of the FMI function names: "fmi2" or "fmi3" */
/* Log a message (category from the status) if its category is enabled */
void log_message(ModelInstance *inst, Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* x as Python's repr(float) writes it ('0.0', '1e-05', 'nan'), into buf[32] */
const char *repr_double(double x, char buf[32]);
/* The first parameter outside its bound or codes as a message, or 0 when all are valid */
int invalid_parameter(const ModelInstance *inst, char *msg, size_t len);

/* ---- provided by the model file ------------------------------------------------------------ */
/* After the values are set to their starts (instantiate and reset) */
void model_reset(ModelInstance *inst);
/* Leave initialization mode: every parameter is within its bound; check what the bounds
 * cannot (log and return Error) and build the model */
Status model_initialize(ModelInstance *inst);
/* Outputs into r[] from the inputs, parameters, state and time */
void calculate_values(ModelInstance *inst);
/* One communication step from t (the FMU's time, as the host gave it); state, arguments
 * and inputs already checked. On OK the glue moves the clock to t + h; on Discard the
 * model has changed nothing. */
Status model_do_step(ModelInstance *inst, double t, double h);
/* After d was copied in from an FMU state: point d's pointers at d's own members */
void model_relink(ModelData *d);
/* Before d is kept in or written to an FMU state: every pointer in d to NULL (the state then
 * holds no heap address: its bytes are the same in every instance and process) */
void model_unlink(ModelData *d);


#if N_STATES > 0
/* ---- Model Exchange, provided by a model file with continuous states -------------------- */
void model_set_states(ModelInstance *inst, const double x[]);
/* The derivatives of the states at the current states, inputs and time */
void model_get_derivatives(ModelInstance *inst, double dx[]);
/* After an accepted integrator step: Warning/OK; Discard asks the host to terminate */
Status model_completed_integrator_step(ModelInstance *inst);
#endif

#ifdef MODEL_N_KNOWNS
/* ---- partial derivatives, by a model file whose data header defines MODEL_N_KNOWNS and
 * MODEL_KNOWNS (the value references of the knowns: its continuous states, then its
 * inputs); the glue then offers fmi2GetDirectionalDerivative, fmi3GetDirectionalDerivative
 * and fmi3GetAdjointDerivative ----------------------------------------------------------- */
/* jac[vr][k] = d(variable vr)/d(known k) at the current state and inputs (in initialization
 * mode: at the start state), for every output and state derivative vr; other rows are not
 * written (the glue fills jac with NaN first). OK, or Warning (logged, every value NaN) when
 * a parameter is invalid. */
Status model_jacobian(ModelInstance *inst, double jac[N_VARS][MODEL_N_KNOWNS]);
#endif

INTERNAL_END
#endif
