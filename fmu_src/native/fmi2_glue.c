/* Generic FMI 2.0 glue (co-simulation, and Model Exchange for a model file with continuous
 * states), driven by the variable table of config.h.
 *
 * Holds what every model shares: the state machine (allowed-state masks in the manner
 * of the Reference FMUs), checks of calls, value references, types, causalities and
 * bounds, logging categories, the dirty flag in front of calculate_values, status
 * functions and fmi2Reset; what the FMI 3.0 glue (fmi3_glue.c) does the same way is in
 * glue.c. A model file (model.h) supplies only its equations. Every message has the
 * words of the Python twin (fmu_src/slaves.py).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#define GLUE_ERROR fmi2Error /* what BEGIN, REFUSE and the others of glue.h return */
#include "glue.h"

const char GLUE_PREFIX[] = "fmi2";

/* Where each function may be called (FMI 2.0, section 4.2.4) is config.h's MASK_fmi2*
 * macros, and the words of the states its STATE_NAMES_fmi2, both written from
 * fmu_src/contract.py (ALLOWED, STATE_WORDS) */
const char *const STATE_NAMES[N_MODEL_STATES] = STATE_NAMES_fmi2;

const char *type_name(char t) {
    return t == 'R' ? TYPE_NAME_fmi2_R : t == 'I' ? TYPE_NAME_fmi2_I : t == 'B' ? TYPE_NAME_fmi2_B
                                                                               : TYPE_NAME_fmi2_S;
}

/* ---- FMI 2.0 functions ---------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    BEGIN(fmi2SetDebugLogging, MASK_fmi2SetDebugLogging);
    return (fmi2Status)set_debug_logging(inst, "fmi2SetDebugLogging", on, n, cat);
}

static void host_logger(void *env, const char *instance, Status status, const char *category,
                        const char *message);

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)resources;
    (void)visible;
    if (!cb || !cb->logger) return NULL;
    const char *who = name ? name : "(null)";
    const char *problem = NULL;
    if (!name || !*name) problem = "fmi2Instantiate: " MSG_empty_name;
    else if (type != fmi2CoSimulation && !(type == fmi2ModelExchange && HAS_MODEL_EXCHANGE))
        problem = HAS_MODEL_EXCHANGE ? "fmi2Instantiate: unknown fmuType"
                                     : "fmi2Instantiate: " MSG_only_cosimulation;
    else if (!guid || strcmp(guid, MODEL_GUID) != 0)
        problem = "fmi2Instantiate: the GUID does not match the modelDescription's " MODEL_GUID;
    if (problem) {
        cb->logger(cb->componentEnvironment, who, fmi2Error, "logStatusError", "%s: %s", who, problem);
        return NULL;
    }
    ModelInstance *inst = calloc(1, sizeof(ModelInstance));
    fmi2CallbackFunctions *keep = calloc(1, sizeof(fmi2CallbackFunctions));
    char *copy = malloc(strlen(name) + 1);
    if (!inst || !keep || !copy) {
        free(inst);
        free(keep);
        free(copy);
        return NULL;
    }
    strcpy(copy, name);
    *keep = *cb;
    inst->name = copy;
    inst->env = keep;
    inst->logger = host_logger;
    inst->log_enabled = loggingOn ? (1u << N_LOG_CATEGORIES) - 1u : 0u;
    inst->model_exchange = type == fmi2ModelExchange;
    reset_values(inst);
    return inst;
}

static void host_logger(void *env, const char *instance, Status status, const char *category,
                        const char *message) {
    const fmi2CallbackFunctions *cb = env;
    cb->logger(cb->componentEnvironment, instance, (fmi2Status)status, category, "%s", message);
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!inst) return;
    free_all_fmu_states(inst);
    free(inst->env);
    free(inst->name);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef;
    (void)tol;
    (void)stopDef;
    (void)stop;
    BEGIN(fmi2SetupExperiment, MASK_fmi2SetupExperiment);
    char v[32];
    if (!isfinite(start))
        REFUSE("%s: " MSG_start_not_finite, inst->name, "fmi2SetupExperiment", repr_double(start, v));
    inst->time = start;
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN(fmi2EnterInitializationMode, MASK_fmi2EnterInitializationMode);
    inst->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN(fmi2ExitInitializationMode, MASK_fmi2ExitInitializationMode);
    return (fmi2Status)exit_initialization(inst);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN(fmi2Terminate, MASK_fmi2Terminate);
    inst->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(fmi2Reset, MASK_fmi2Reset);
    reset_values(inst);
    return fmi2OK;
}

/* ---- get and set ---------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    BEGIN(fmi2GetReal, MASK_fmi2Get);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2GetReal", vr[k], 'R')) return fmi2Error;
    refresh(inst);
    for (size_t k = 0; k < n; k++) v[k] = inst->r[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    BEGIN(fmi2GetInteger, MASK_fmi2Get);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2GetInteger", vr[k], 'I')) return fmi2Error;
    for (size_t k = 0; k < n; k++) v[k] = inst->i[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    BEGIN(fmi2GetBoolean, MASK_fmi2Get);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2GetBoolean", vr[k], 'B')) return fmi2Error;
    for (size_t k = 0; k < n; k++) v[k] = inst->i[vr[k]] ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)v;
    BEGIN(fmi2GetString, MASK_fmi2Get);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2GetString", vr[k], 'S')) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    BEGIN(fmi2SetReal, MASK_fmi2Set);
    for (size_t k = 0; k < n; k++) /* all or nothing */
        if (check_vr(inst, "fmi2SetReal", vr[k], 'R') || check_settable(inst, "fmi2SetReal", vr[k], v[k]))
            return fmi2Error;
    for (size_t k = 0; k < n; k++) inst->r[vr[k]] = v[k];
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    BEGIN(fmi2SetInteger, MASK_fmi2Set);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2SetInteger", vr[k], 'I') ||
            check_settable(inst, "fmi2SetInteger", vr[k], (double)v[k]))
            return fmi2Error;
    for (size_t k = 0; k < n; k++) inst->i[vr[k]] = v[k];
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    BEGIN(fmi2SetBoolean, MASK_fmi2Set);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2SetBoolean", vr[k], 'B') ||
            check_settable(inst, "fmi2SetBoolean", vr[k], v[k] ? 1.0 : 0.0))
            return fmi2Error;
    for (size_t k = 0; k < n; k++) inst->i[vr[k]] = v[k] != fmi2False;
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)v;
    BEGIN(fmi2SetString, MASK_fmi2Set);
    for (size_t k = 0; k < n; k++)
        if (check_vr(inst, "fmi2SetString", vr[k], 'S')) return fmi2Error;
    return fmi2OK;
}

/* ---- FMU state (the bodies are glue.c's, shared with FMI 3.0) ------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    BEGIN(fmi2GetFMUstate, MASK_fmi2FMUState);
    return (fmi2Status)get_fmu_state(inst, "fmi2GetFMUstate", s);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    BEGIN(fmi2SetFMUstate, MASK_fmi2FMUState);
    return (fmi2Status)set_fmu_state(inst, "fmi2SetFMUstate", s);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    BEGIN(fmi2FreeFMUstate, MASK_fmi2FMUState);
    return (fmi2Status)free_fmu_state(inst, "fmi2FreeFMUstate", s);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    BEGIN(fmi2SerializedFMUstateSize, MASK_fmi2FMUState);
    return (fmi2Status)serialized_fmu_state_size(inst, "fmi2SerializedFMUstateSize", s, n);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    BEGIN(fmi2SerializeFMUstate, MASK_fmi2FMUState);
    return (fmi2Status)serialize_fmu_state(inst, "fmi2SerializeFMUstate", s, (unsigned char *)b, n);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    BEGIN(fmi2DeSerializeFMUstate, MASK_fmi2FMUState);
    return (fmi2Status)deserialize_fmu_state(inst, "fmi2DeSerializeFMUstate", (const unsigned char *)b,
                                             n, s);
}

/* ---- partial derivatives, and what this FMU does not offer (its capability flags say so) ---- */

#ifdef MODEL_N_KNOWNS /* the model offers partial derivatives (glue.c) */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    BEGIN(fmi2GetDirectionalDerivative, MASK_fmi2GetDirectionalDerivative);
    return (fmi2Status)partial_derivatives(inst, "fmi2GetDirectionalDerivative", 0, u, nu, z, nz, dv, dz);
}
#else
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    UNSUPPORTED(fmi2GetDirectionalDerivative, MASK_fmi2GetDirectionalDerivative,
                "providesDirectionalDerivative is false");
}
#endif
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)vr;
    (void)n;
    (void)o;
    (void)v;
    UNSUPPORTED(fmi2SetRealInputDerivatives, MASK_fmi2SetRealInputDerivatives,
                "canInterpolateInputs is false");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)vr;
    (void)n;
    (void)o;
    (void)v;
    UNSUPPORTED(fmi2GetRealOutputDerivatives, MASK_fmi2GetRealOutputDerivatives,
                "maxOutputDerivativeOrder is 0");
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    /* fmi2DoStep never returns fmi2Pending, so there is never a step to cancel */
    BEGIN(fmi2CancelStep, MASK_fmi2CancelStep);
    return fmi2Error;
}

/* ---- stepping ---------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    (void)noPrior;
    BEGIN(fmi2DoStep, MASK_fmi2DoStep);
    return (fmi2Status)do_step(inst, t, h);
}

/* ---- status ------------------------------------------------------------------------------------ */

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    BEGIN(fmi2GetStatus, MASK_fmi2GetStatus);
    if (k != fmi2DoStepStatus)
        REFUSE("%s: fmi2GetStatus: status kind %d has no fmi2Status value", inst->name, (int)k);
    *v = (fmi2Status)inst->last_step;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    BEGIN(fmi2GetRealStatus, MASK_fmi2GetStatus);
    if (k != fmi2LastSuccessfulTime)
        REFUSE("%s: fmi2GetRealStatus: status kind %d has no Real value", inst->name, (int)k);
    *v = inst->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)v;
    BEGIN(fmi2GetIntegerStatus, MASK_fmi2GetStatus);
    REFUSE("%s: fmi2GetIntegerStatus: status kind %d has no Integer value", inst->name, (int)k);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    BEGIN(fmi2GetBooleanStatus, MASK_fmi2GetStatus);
    if (k != fmi2Terminated)
        REFUSE("%s: fmi2GetBooleanStatus: status kind %d has no Boolean value", inst->name, (int)k);
    /* after a discarded step the FMU cannot go on (unless the host sets an earlier FMU state) */
    *v = inst->state == StepFailed || inst->state == Terminated ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)v;
    BEGIN(fmi2GetStringStatus, MASK_fmi2GetStatus);
    REFUSE("%s: fmi2GetStringStatus: status kind %d: no step is pending (fmi2DoStep never returns "
           "fmi2Pending)", inst->name, (int)k);
}

/* ---- Model Exchange (HAS_MODEL_EXCHANGE: the model file has continuous states; the
 * functions' bodies are glue.c's, shared with FMI 3.0) -------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN_ME(fmi2EnterEventMode, MASK_fmi2EnterEventMode);
    inst->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    BEGIN_ME(fmi2NewDiscreteStates, MASK_fmi2NewDiscreteStates);
    if (!info) REFUSE("%s: fmi2NewDiscreteStates: fmi2EventInfo is NULL", inst->name);
    /* no events: nothing discrete, no time event */
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN_ME(fmi2EnterContinuousTimeMode, MASK_fmi2EnterContinuousTimeMode);
    inst->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN_ME(fmi2CompletedIntegratorStep, MASK_fmi2CompletedIntegratorStep);
    int stop = completed_integrator_step(inst);
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = stop ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN_ME(fmi2SetTime, MASK_fmi2SetTime);
    inst->time = time;
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN_ME(fmi2SetContinuousStates, MASK_fmi2SetContinuousStates);
    return (fmi2Status)set_continuous_states(inst, "fmi2SetContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    BEGIN_ME(fmi2GetDerivatives, MASK_fmi2GetDerivatives);
    return (fmi2Status)get_state_derivatives(inst, "fmi2GetDerivatives", dx, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    (void)z;
    BEGIN_ME(fmi2GetEventIndicators, MASK_fmi2GetEventIndicators);
    return (fmi2Status)get_event_indicators(inst, "fmi2GetEventIndicators", nz);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN_ME(fmi2GetContinuousStates, MASK_fmi2GetContinuousStates);
    return (fmi2Status)get_continuous_states(inst, "fmi2GetContinuousStates", x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN_ME(fmi2GetNominalsOfContinuousStates, MASK_fmi2GetNominalsOfContinuousStates);
    return (fmi2Status)get_state_nominals(inst, "fmi2GetNominalsOfContinuousStates", x_nominal, nx);
}
