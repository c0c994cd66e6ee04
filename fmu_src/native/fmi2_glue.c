/* Generic FMI 2.0 co-simulation glue, driven by the variable table of config.h.
 *
 * Holds what every model shares: the state machine (allowed-state masks in the manner
 * of the Reference FMUs), checks of calls, value references, types, causalities and
 * bounds, logging categories, the dirty flag in front of calculate_values, status
 * functions and fmi2Reset. A model file (model.h) supplies only its equations. Every
 * message has the words of the Python twin (fmu_src/slaves.py).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

const VarInfo VARS[N_VARS] = VAR_TABLE;

/* ---- where each function may be called (FMI 2.0, section 4.2.4) ---------------------------- */
#define ME_MODES (EventMode | ContinuousTimeMode)
#define MASK_fmi2SetDebugLogging (Instantiated | InitializationMode | ME_MODES | StepComplete | StepFailed | Terminated | ErrorState)
#define MASK_fmi2FreeInstance MASK_fmi2SetDebugLogging
#define MASK_fmi2SetupExperiment Instantiated
#define MASK_fmi2EnterInitializationMode Instantiated
#define MASK_fmi2ExitInitializationMode InitializationMode
#define MASK_fmi2Terminate (ME_MODES | StepComplete | StepFailed)
#define MASK_fmi2Reset MASK_fmi2FreeInstance
#define MASK_fmi2Get (InitializationMode | ME_MODES | StepComplete | StepFailed | Terminated | ErrorState)
#define MASK_fmi2Set (Instantiated | InitializationMode | ME_MODES | StepComplete)
#define MASK_fmi2FMUstate MASK_fmi2FreeInstance
#define MASK_fmi2GetDirectionalDerivative MASK_fmi2Get
#define MASK_fmi2SetRealInputDerivatives (Instantiated | InitializationMode | StepComplete)
#define MASK_fmi2GetRealOutputDerivatives (StepComplete | StepFailed | Terminated | ErrorState)
#define MASK_fmi2DoStep StepComplete
#define MASK_fmi2CancelStep 0
#define MASK_fmi2GetStatus (StepComplete | StepFailed | Terminated)
/* Model Exchange */
#define MASK_fmi2EnterEventMode ME_MODES
#define MASK_fmi2NewDiscreteStates EventMode
#define MASK_fmi2EnterContinuousTimeMode EventMode
#define MASK_fmi2CompletedIntegratorStep ContinuousTimeMode
#define MASK_fmi2SetTime ME_MODES
#define MASK_fmi2SetContinuousStates ContinuousTimeMode
#define MASK_fmi2GetEventIndicators (InitializationMode | ME_MODES | Terminated | ErrorState)
#define MASK_fmi2GetContinuousStates MASK_fmi2GetEventIndicators
#define MASK_fmi2GetDerivatives (ME_MODES | Terminated | ErrorState)
#define MASK_fmi2GetNominalsOfContinuousStates (Instantiated | ME_MODES | Terminated | ErrorState)

static const char *state_name(ModelState s) {
    switch (s) {
    case Instantiated: return "instantiated";
    case InitializationMode: return "initialization mode";
    case StepComplete: return "step complete";
    case StepFailed: return "step failed";
    case Terminated: return "terminated";
    case ErrorState: return "error";
    case FatalState: return "fatal";
    case EventMode: return "event mode";
    case ContinuousTimeMode: return "continuous-time mode";
    default: return "start and end";
    }
}

static const char *const LOG_CATEGORY[N_LOG_CATEGORIES] = LOG_CATEGORY_NAMES;
enum { LOG_ALL = N_LOG_CATEGORIES - 1 }; /* "logAll": every message */

static int category_of(Status s) {
    switch (s) {
    case Warning: return 0;
    case Discard: return 1;
    case Error: return 2;
    case Fatal: return 3;
    default: return LOG_ALL;
    }
}

void log_message(ModelInstance *inst, Status status, const char *fmt, ...) {
    int cat = category_of(status);
    if (!inst->logger) return;
    if (!(inst->log_enabled & (1u << cat)) && !(inst->log_enabled & (1u << LOG_ALL))) return;
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->logger(inst->env, inst->name, status, LOG_CATEGORY[cat], buf);
}

/* The call is refused: nothing changes, the host learns why */
#define REFUSE(...)                                                                  \
    do {                                                                             \
        log_message(inst, Error, __VA_ARGS__);                                       \
        return fmi2Error;                                                            \
    } while (0)

static int allowed_state(ModelInstance *inst, const char *function, int mask) {
    if (inst->state & mask) return 1;
    log_message(inst, Error, "%s: %s is not allowed in state %s", inst->name, function,
                state_name(inst->state));
    return 0;
}

#define BEGIN(F, MASK)                                                               \
    ModelInstance *inst = (ModelInstance *)c;                                        \
    if (!inst) return fmi2Error;                                                     \
    if (!allowed_state(inst, #F, MASK)) return fmi2Error

const char *repr_double(double x, char buf[32]) {
    if (isnan(x)) return strcpy(buf, "nan");
    if (isinf(x)) return strcpy(buf, x > 0 ? "inf" : "-inf");
    char e[40], digits[24];
    int p, n = 0, exp10;
    for (p = 1; p <= 17; p++) { /* the shortest digits that give x back, as repr */
        snprintf(e, sizeof e, "%.*e", p - 1, x);
        if (strtod(e, NULL) == x) break;
    }
    const char *s = e;
    int neg = *s == '-';
    if (neg) s++;
    for (; *s && *s != 'e'; s++)
        if (*s >= '0' && *s <= '9') digits[n++] = *s;
    exp10 = atoi(s + 1);
    while (n > 1 && digits[n - 1] == '0') n--;
    digits[n] = '\0';
    int decpt = exp10 + 1; /* x = 0.digits * 10^decpt */
    char *o = buf;
    if (neg) *o++ = '-';
    if (x == 0.0) {
        strcpy(o, "0.0");
        return buf;
    }
    if (decpt <= -4 || decpt > 16) { /* d[.ddd]e+XX */
        *o++ = digits[0];
        if (n > 1) {
            *o++ = '.';
            memcpy(o, digits + 1, (size_t)(n - 1));
            o += n - 1;
        }
        sprintf(o, "e%c%02d", exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
    } else if (decpt <= 0) { /* 0.000ddd */
        *o++ = '0';
        *o++ = '.';
        for (int k = 0; k < -decpt; k++) *o++ = '0';
        strcpy(o, digits);
    } else if (decpt >= n) { /* ddd000.0 */
        memcpy(o, digits, (size_t)n);
        o += n;
        for (int k = n; k < decpt; k++) *o++ = '0';
        strcpy(o, ".0");
    } else { /* dd.ddd */
        memcpy(o, digits, (size_t)decpt);
        o += decpt;
        *o++ = '.';
        strcpy(o, digits + decpt);
    }
    return buf;
}

static const char *type_name(char t) {
    return t == 'R' ? "Real" : t == 'I' ? "Integer" : t == 'B' ? "Boolean" : "String";
}

/* What is wrong with value v for variable vr ("must be > 0"), or NULL */
static const char *violation(int vr, double v, char *buf, size_t len) {
    const VarInfo *info = &VARS[vr];
    if (!(info->flags & VAR_CHECKED)) return NULL;
    if (info->flags & VAR_CODES) {
        if (v >= info->min && v <= info->max) return NULL;
        snprintf(buf, len, "is not a known code (%s)", info->codes);
        return buf;
    }
    if (isnan(v) || (isinf(v) && !((info->flags & VAR_ALLOW_INF) && v > 0.0))) {
        if (!(isinf(v) && (info->flags & VAR_HAS_MIN) && v < 0.0)) return "is not finite";
    }
    if (info->flags & VAR_HAS_MIN) {
        if ((info->flags & VAR_MIN_STRICT) ? !(v > info->min) : !(v >= info->min)) {
            snprintf(buf, len, "must be %s %g", (info->flags & VAR_MIN_STRICT) ? ">" : ">=",
                     info->min);
            return buf;
        }
    }
    if ((info->flags & VAR_HAS_MAX) && !(v <= info->max)) {
        snprintf(buf, len, "must be <= %g", info->max);
        return buf;
    }
    return NULL;
}

static void value_text(const ModelInstance *inst, int vr, char buf[32]) {
    if (VARS[vr].type == 'R') repr_double(inst->r[vr], buf);
    else snprintf(buf, 32, "%d", inst->i[vr]);
}

int invalid_parameter(const ModelInstance *inst, char *msg, size_t len) {
    for (int vr = 0; vr < N_VARS; vr++) {
        char why[256], value[32];
        if (VARS[vr].causality != 'p' || VARS[vr].type == 'B') continue;
        double v = VARS[vr].type == 'R' ? inst->r[vr] : (double)inst->i[vr];
        const char *problem = violation(vr, v, why, sizeof why);
        if (problem) {
            value_text(inst, vr, value);
            snprintf(msg, len, "parameter %s = %s %s", VARS[vr].name, value, problem);
            return 1;
        }
    }
    return 0;
}

static void reset_values(ModelInstance *inst) {
    for (int vr = 0; vr < N_VARS; vr++) {
        inst->r[vr] = VARS[vr].type == 'R' ? VARS[vr].start : 0.0;
        inst->i[vr] = VARS[vr].type == 'R' ? 0 : (int)VARS[vr].start;
    }
    inst->time = 0.0;
    inst->state = Instantiated;
    inst->dirty = 1;
    inst->last_step = OK;
    model_reset(inst);
}

/* ---- FMI 2.0 functions ---------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    BEGIN(fmi2SetDebugLogging, MASK_fmi2SetDebugLogging);
    unsigned bits = 0;
    if (n == 0) bits = (1u << N_LOG_CATEGORIES) - 1u;
    for (size_t k = 0; k < n; k++) {
        int found = -1;
        for (int j = 0; j < N_LOG_CATEGORIES; j++)
            if (cat && cat[k] && strcmp(cat[k], LOG_CATEGORY[j]) == 0) found = j;
        if (found < 0)
            REFUSE("%s: fmi2SetDebugLogging: unknown log category '%s' (known: %s)", inst->name,
                   cat && cat[k] ? cat[k] : "(null)", LOG_CATEGORY_LIST);
        bits |= 1u << found;
    }
    if (on) inst->log_enabled |= bits;
    else inst->log_enabled &= ~bits;
    return fmi2OK;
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
    if (!name || !*name) problem = "fmi2Instantiate: instanceName is empty";
    else if (type != fmi2CoSimulation && !(type == fmi2ModelExchange && HAS_MODEL_EXCHANGE))
        problem = HAS_MODEL_EXCHANGE ? "fmi2Instantiate: unknown fmuType"
                                     : "fmi2Instantiate: only co-simulation is supported";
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
        REFUSE("%s: fmi2SetupExperiment: startTime = %s is not finite", inst->name, repr_double(start, v));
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
    char msg[512];
    if (invalid_parameter(inst, msg, sizeof msg)) {
        inst->state = ErrorState;
        REFUSE("%s: %s", inst->name, msg);
    }
    if (model_initialize(inst) != OK) {
        inst->state = ErrorState;
        return fmi2Error;
    }
    inst->state = inst->model_exchange ? EventMode : StepComplete;
    inst->dirty = 1;
    return fmi2OK;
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

/* 0 when vr names a variable of type t (and, to set it, one that may be set now) */
static int check_vr(ModelInstance *inst, const char *function, fmi2ValueReference vr, char t) {
    if (vr >= N_VARS) {
        log_message(inst, Error, "%s: %s: no variable has value reference %u", inst->name, function,
                    (unsigned)vr);
        return 1;
    }
    if (VARS[vr].type != t) {
        log_message(inst, Error, "%s: %s: %s (value reference %u) is of type %s, not %s", inst->name,
                    function, VARS[vr].name, (unsigned)vr, type_name(VARS[vr].type), type_name(t));
        return 1;
    }
    return 0;
}

static int check_settable(ModelInstance *inst, const char *function, fmi2ValueReference vr,
                          double value) {
    const VarInfo *v = &VARS[vr];
    if (v->causality == 'o' || v->causality == 'l') {
        log_message(inst, Error, "%s: %s: %s is %s: it cannot be set", inst->name, function, v->name,
                    v->causality == 'o' ? "an output" : "calculated by the FMU");
        return 1;
    }
    int mask = v->causality == 'i' || v->variability == 't'
                   ? (Instantiated | InitializationMode | StepComplete | ME_MODES)
                   : (Instantiated | InitializationMode);
    if (!(inst->state & mask)) {
        if (v->causality == 'p' && inst->state == StepComplete)
            log_message(inst, Error, "%s: %s: parameter %s is %s: it cannot be set in state %s (only "
                        "before fmi2ExitInitializationMode)", inst->name, function, v->name,
                        v->variability == 'f' ? "fixed" : "tunable", state_name(inst->state));
        else
            log_message(inst, Error, "%s: %s: %s cannot be set in state %s", inst->name, function,
                        v->name, state_name(inst->state));
        return 1;
    }
    if (v->causality == 'p' && (inst->state & (StepComplete | ME_MODES))) { /* a tunable one */
        char why[256], text[32];
        const char *problem = violation((int)vr, value, why, sizeof why);
        if (problem) {
            if (v->type == 'R') repr_double(value, text);
            else snprintf(text, sizeof text, "%d", (int)value);
            log_message(inst, Error, "%s: %s: parameter %s = %s %s", inst->name, function, v->name,
                        text, problem);
            return 1;
        }
    }
    return 0;
}

static void refresh(ModelInstance *inst) {
    if (inst->dirty) {
        calculate_values(inst);
        inst->dirty = 0;
    }
}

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

/* ---- what this FMU does not offer (canGetAndSetFMUstate etc. are false) ---------------------- */

#define UNSUPPORTED(F, MASK, WHY)                                                    \
    ModelInstance *inst = (ModelInstance *)c;                                        \
    if (!inst) return fmi2Error;                                                     \
    if (!allowed_state(inst, #F, MASK)) return fmi2Error;                            \
    REFUSE("%s: %s is not supported (%s)", inst->name, #F, WHY)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    UNSUPPORTED(fmi2GetFMUstate, MASK_fmi2FMUstate, "canGetAndSetFMUstate is false");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    UNSUPPORTED(fmi2SetFMUstate, MASK_fmi2FMUstate, "canGetAndSetFMUstate is false");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    UNSUPPORTED(fmi2FreeFMUstate, MASK_fmi2FMUstate, "canGetAndSetFMUstate is false");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    UNSUPPORTED(fmi2SerializedFMUstateSize, MASK_fmi2FMUstate, "canSerializeFMUstate is false");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    UNSUPPORTED(fmi2SerializeFMUstate, MASK_fmi2FMUstate, "canSerializeFMUstate is false");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b;
    (void)n;
    (void)s;
    UNSUPPORTED(fmi2DeSerializeFMUstate, MASK_fmi2FMUstate, "canSerializeFMUstate is false");
}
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

/* math.isclose(t, expected, rel_tol=1e-9, abs_tol=1e-9*max(h, 1e-300)), as the Python twin */
static int time_matches(double t, double expected, double h) {
    double d = fabs(t - expected), rel = 1e-9 * fmax(fabs(t), fabs(expected));
    double abs_tol = 1e-9 * fmax(h, 1e-300);
    return t == expected || d <= fmax(rel, abs_tol);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    (void)noPrior;
    BEGIN(fmi2DoStep, MASK_fmi2DoStep);
    char a[32], b[32];
    Status status = OK;
    if (!(h > 0.0 && isfinite(h))) {
        log_message(inst, Error, "%s: communicationStepSize = %s must be > 0", inst->name,
                    repr_double(h, a));
        status = Discard;
    } else if (!time_matches(t, inst->time, h)) {
        log_message(inst, Error, "%s: currentCommunicationPoint = %s but the FMU is at t = %s",
                    inst->name, repr_double(t, a), repr_double(inst->time, b));
        status = Discard;
    } else {
        for (int vr = 0; vr < N_VARS && status == OK; vr++) {
            char why[256];
            if (VARS[vr].causality != 'i' || VARS[vr].type != 'R') continue;
            if (violation(vr, inst->r[vr], why, sizeof why)) {
                log_message(inst, Error, "%s: input %s = %s%s%s at t = %s", inst->name, VARS[vr].name,
                            repr_double(inst->r[vr], a), *VARS[vr].unit ? " " : "", VARS[vr].unit,
                            repr_double(t, b));
                status = Discard;
            }
        }
    }
    if (status == OK) status = model_do_step(inst, t, h);
    inst->last_step = status;
    if (status == OK || status == Warning) {
        inst->time = t + h;
        inst->dirty = 1;
        inst->state = StepComplete;
    } else {
        inst->state = StepFailed;
    }
    return (fmi2Status)status;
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
    /* after a discarded step the FMU cannot go on (it has no FMU state to go back to) */
    *v = inst->state == StepFailed || inst->state == Terminated ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)v;
    BEGIN(fmi2GetStringStatus, MASK_fmi2GetStatus);
    REFUSE("%s: fmi2GetStringStatus: status kind %d: no step is pending (fmi2DoStep never returns "
           "fmi2Pending)", inst->name, (int)k);
}

/* ---- Model Exchange (HAS_MODEL_EXCHANGE: the model file has continuous states) -------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN(fmi2EnterEventMode, MASK_fmi2EnterEventMode);
    inst->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    BEGIN(fmi2NewDiscreteStates, MASK_fmi2NewDiscreteStates);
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
    BEGIN(fmi2EnterContinuousTimeMode, MASK_fmi2EnterContinuousTimeMode);
    inst->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(fmi2CompletedIntegratorStep, MASK_fmi2CompletedIntegratorStep);
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
#if N_STATES > 0
    if (model_completed_integrator_step(inst) == Discard) *terminateSimulation = fmi2True;
#endif
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN(fmi2SetTime, MASK_fmi2SetTime);
    inst->time = time;
    inst->dirty = 1;
    return fmi2OK;
}

static int check_nx(ModelInstance *inst, const char *function, size_t nx) {
    if (nx == N_STATES) return 0;
    log_message(inst, Error, "%s: %s: %u continuous states given, the FMU has %d", inst->name, function,
                (unsigned)nx, N_STATES);
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN(fmi2SetContinuousStates, MASK_fmi2SetContinuousStates);
    if (check_nx(inst, "fmi2SetContinuousStates", nx)) return fmi2Error;
#if N_STATES > 0
    model_set_states(inst, x);
#else
    (void)x;
#endif
    inst->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    BEGIN(fmi2GetDerivatives, MASK_fmi2GetDerivatives);
    if (check_nx(inst, "fmi2GetDerivatives", nx)) return fmi2Error;
#if N_STATES > 0
    model_get_derivatives(inst, dx);
#else
    (void)dx;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    (void)z;
    BEGIN(fmi2GetEventIndicators, MASK_fmi2GetEventIndicators);
    if (nz != 0)
        REFUSE("%s: fmi2GetEventIndicators: %u event indicators asked for, the FMU has none", inst->name,
               (unsigned)nz);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN(fmi2GetContinuousStates, MASK_fmi2GetContinuousStates);
    if (check_nx(inst, "fmi2GetContinuousStates", nx)) return fmi2Error;
#if N_STATES > 0
    static const int state_vr[N_STATES] = STATE_VRS;
    refresh(inst); /* in initialization mode: the start state from the parameters */
    for (int k = 0; k < N_STATES; k++) x[k] = inst->r[state_vr[k]];
#else
    (void)x;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN(fmi2GetNominalsOfContinuousStates, MASK_fmi2GetNominalsOfContinuousStates);
    if (check_nx(inst, "fmi2GetNominalsOfContinuousStates", nx)) return fmi2Error;
#if N_STATES > 0
    static const double nominal[N_STATES] = STATE_NOMINALS;
    for (int k = 0; k < N_STATES; k++) x_nominal[k] = nominal[k];
#else
    (void)x_nominal;
#endif
    return fmi2OK;
}
