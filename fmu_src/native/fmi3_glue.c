/* Generic FMI 3.0 glue (co-simulation, and Model Exchange for a model file with continuous
 * states), driven by the variable table of config.h.
 *
 * The FMI 3.0 twin of fmi2_glue.c, for the same model files (model.h): the co-simulation
 * state machine of FMI 3.0 (instantiated -> initialization mode -> step mode ->
 * terminated; no configuration mode, no event mode in co-simulation, no clocks), the
 * Model Exchange one (initialization mode -> event mode <-> continuous-time mode ->
 * terminated; no events), Float64/Int32/Boolean get and set with nValues, fmi3DoStep's
 * out-arguments, fmi3Reset and logging categories. What both versions do the same way
 * (checks, bounds, words, stepping, the Model Exchange functions' bodies) is in glue.c.
 *
 * FMI 3.0 has no "step failed" state: a discarded step leaves the FMU in step mode with
 * terminateSimulation = true. That sub-state ("step mode after a discarded step") allows
 * what FMI 2.0's step failed allows: getting values, FMU state (a host may go back to an
 * earlier one), fmi3Terminate, fmi3Reset and fmi3FreeInstance.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#define GLUE_ERROR fmi3Error /* what BEGIN, REFUSE and the others of glue.h return */
#include "glue.h"

const char GLUE_PREFIX[] = "fmi3";

/* Where each function may be called (FMI 3.0, co-simulation and Model Exchange state
 * machines; a co-simulation instance is never in event or continuous-time mode, a Model
 * Exchange one never in step mode) is config.h's MASK_fmi3* macros, and the words of the
 * states its STATE_NAMES_fmi3, both written from fmu_src/contract.py (ALLOWED,
 * STATE_WORDS) */
const char *const STATE_NAMES[N_MODEL_STATES] = STATE_NAMES_fmi3;

/* The contract's types as config.h names them (TYPE_NAME_fmi3_*), and the other types of
 * FMI 3.0, which no variable has */
const char *type_name(char t) {
    switch (t) {
    case 'R': return TYPE_NAME_fmi3_R;
    case 'I': return TYPE_NAME_fmi3_I;
    case 'B': return TYPE_NAME_fmi3_B;
    case 'S': return TYPE_NAME_fmi3_S;
    case 'f': return "Float32";
    case '1': return "Int8";
    case '2': return "UInt8";
    case '3': return "Int16";
    case '4': return "UInt16";
    case '5': return "UInt32";
    case '6': return "Int64";
    case '7': return "UInt64";
    case 'Y': return "Binary";
    default: return "Clock";
    }
}

/* FMI 3.0 declares the independent variable: time, value reference N_VARS (after the table) */
#define VR_TIME N_VARS

/* check_vr of glue.c, knowing time too */
static int check_vr3(ModelInstance *inst, const char *function, unsigned vr, char t) {
    if (vr != VR_TIME) return check_vr(inst, function, vr, t);
    if (t == 'R') return 0;
    log_message(inst, Error, "%s: " MSG_time_type, inst->name, function, vr, type_name(t));
    return 1;
}

/* Every variable is a scalar: one value per value reference */
static int check_n(ModelInstance *inst, const char *function, size_t nvr, size_t nv) {
    if (nv == nvr) return 0;
    log_message(inst, Error, "%s: %s: nValues = %lu, but the %lu value references name scalars: "
                "nValues must be %lu", inst->name, function, (unsigned long)nv, (unsigned long)nvr,
                (unsigned long)nvr);
    return 1;
}

/* ---- instances -------------------------------------------------------------------------------- */

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Host;

static void host_logger(void *env, const char *instance, Status status, const char *category,
                        const char *message) {
    const Host *host = env;
    (void)instance; /* FMI 3.0's callback has no instance name: the message starts with it */
    host->log(host->env, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    BEGIN(fmi3SetDebugLogging, MASK_fmi3SetDebugLogging);
    return (fmi3Status)set_debug_logging(inst, "fmi3SetDebugLogging", on, n, cat);
}

static void refuse_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *who,
                            const char *function, const char *problem) {
    char buf[512];
    if (!log) return;
    snprintf(buf, sizeof buf, "%s: %s: %s", who, function, problem);
    log(env, fmi3Error, "logStatusError", buf);
}

/* A new instance (Model Exchange or co-simulation), or NULL when out of memory */
static ModelInstance *new_instance(const char *name, int model_exchange, fmi3Boolean loggingOn,
                                   fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    ModelInstance *inst = calloc(1, sizeof(ModelInstance));
    Host *host = calloc(1, sizeof(Host));
    char *copy = malloc(strlen(name) + 1);
    if (!inst || !host || !copy) {
        free(inst);
        free(host);
        free(copy);
        return NULL;
    }
    strcpy(copy, name);
    host->env = env;
    host->log = log;
    inst->name = copy;
    inst->env = host;
    inst->logger = log ? host_logger : NULL;
    inst->log_enabled = loggingOn ? (1u << N_LOG_CATEGORIES) - 1u : 0u;
    inst->model_exchange = model_exchange;
    reset_values(inst);
    return inst;
}

/* What is wrong with the instance name or the token, or NULL */
static const char *instance_problem(const char *name, const char *token) {
    if (!name || !*name) return MSG_empty_name;
    if (!token || strcmp(token, MODEL_GUID) != 0)
        return "the instantiation token does not match the modelDescription's " MODEL_GUID;
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resources;
    (void)visible;
    (void)earlyReturnAllowed; /* the FMU never returns early */
    (void)required;
    (void)intermediateUpdate;
    const char *problem = instance_problem(name, token);
    if (!problem && eventModeUsed)
        problem = "eventModeUsed is true, but the FMU has no event mode (hasEventMode is false)";
    if (!problem && nRequired > 0)
        problem = "requiredIntermediateVariables given, but the FMU has no intermediate update "
                  "(providesIntermediateUpdate is false)";
    if (problem) {
        refuse_instance(env, log, name ? name : "(null)", "fmi3InstantiateCoSimulation", problem);
        return NULL;
    }
    return new_instance(name, 0, loggingOn, env, log);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)resources;
    (void)visible;
    const char *problem = HAS_MODEL_EXCHANGE ? instance_problem(name, token) : MSG_only_cosimulation;
    if (problem) {
        refuse_instance(env, log, name ? name : "(null)", "fmi3InstantiateModelExchange", problem);
        return NULL;
    }
    return new_instance(name, 1, loggingOn, env, log);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)token;
    (void)resources;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    refuse_instance(env, log, name ? name : "(null)", "fmi3InstantiateScheduledExecution",
                    MSG_only_cosimulation);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!inst) return;
    free_all_fmu_states(inst);
    free(inst->env);
    free(inst->name);
    free(inst);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    (void)tolDef;
    (void)tol;
    (void)stopDef;
    (void)stop;
    BEGIN(fmi3EnterInitializationMode, MASK_fmi3EnterInitializationMode);
    char v[32];
    if (!isfinite(start))
        REFUSE("%s: " MSG_start_not_finite, inst->name, "fmi3EnterInitializationMode",
               repr_double(start, v));
    inst->time = start;
    inst->dirty = 1;
    inst->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    BEGIN(fmi3ExitInitializationMode, MASK_fmi3ExitInitializationMode);
    return (fmi3Status)exit_initialization(inst);
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    BEGIN(fmi3Terminate, MASK_fmi3Terminate);
    inst->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    BEGIN(fmi3Reset, MASK_fmi3Reset);
    reset_values(inst);
    return fmi3OK;
}

/* ---- get and set: Float64, Int32 and Boolean variables; every other type has none --------- */

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[],
                          size_t nv) {
    BEGIN(fmi3GetFloat64, MASK_fmi3Get);
    if (check_n(inst, "fmi3GetFloat64", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3GetFloat64", vr[k], 'R')) return fmi3Error;
    refresh(inst);
    for (size_t k = 0; k < n; k++) v[k] = vr[k] == VR_TIME ? inst->time : inst->r[vr[k]];
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[],
                        size_t nv) {
    BEGIN(fmi3GetInt32, MASK_fmi3Get);
    if (check_n(inst, "fmi3GetInt32", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3GetInt32", vr[k], 'I')) return fmi3Error;
    for (size_t k = 0; k < n; k++) v[k] = inst->i[vr[k]];
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean v[],
                          size_t nv) {
    BEGIN(fmi3GetBoolean, MASK_fmi3Get);
    if (check_n(inst, "fmi3GetBoolean", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3GetBoolean", vr[k], 'B')) return fmi3Error;
    for (size_t k = 0; k < n; k++) v[k] = inst->i[vr[k]] ? fmi3True : fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[],
                          size_t nv) {
    BEGIN(fmi3SetFloat64, MASK_fmi3Set);
    if (check_n(inst, "fmi3SetFloat64", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++) { /* all or nothing */
        if (vr[k] == VR_TIME)
            REFUSE("%s: " MSG_time_not_settable, inst->name, "fmi3SetFloat64");
        if (check_vr(inst, "fmi3SetFloat64", vr[k], 'R') || check_settable(inst, "fmi3SetFloat64", vr[k], v[k]))
            return fmi3Error;
    }
    for (size_t k = 0; k < n; k++) inst->r[vr[k]] = v[k];
    inst->dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 v[],
                        size_t nv) {
    BEGIN(fmi3SetInt32, MASK_fmi3Set);
    if (check_n(inst, "fmi3SetInt32", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3SetInt32", vr[k], 'I') ||
            check_settable(inst, "fmi3SetInt32", vr[k], (double)v[k]))
            return fmi3Error;
    for (size_t k = 0; k < n; k++) inst->i[vr[k]] = v[k];
    inst->dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean v[],
                          size_t nv) {
    BEGIN(fmi3SetBoolean, MASK_fmi3Set);
    if (check_n(inst, "fmi3SetBoolean", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3SetBoolean", vr[k], 'B') ||
            check_settable(inst, "fmi3SetBoolean", vr[k], v[k] ? 1.0 : 0.0))
            return fmi3Error;
    for (size_t k = 0; k < n; k++) inst->i[vr[k]] = v[k] ? 1 : 0;
    inst->dirty = 1;
    return fmi3OK;
}

/* A type of which the FMU has no variable: every value reference is refused with the reason */
#define NO_GETTER(F, T, CTYPE)                                                                  \
    fmi3Status F(fmi3Instance c, const fmi3ValueReference vr[], size_t n, CTYPE v[], size_t nv) { \
        (void)v;                                                                                \
        BEGIN(F, MASK_fmi3Get);                                                                 \
        if (check_n(inst, #F, n, nv)) return fmi3Error;                                         \
        for (size_t k = 0; k < n; k++)                                                          \
            if (check_vr3(inst, #F, vr[k], T)) return fmi3Error;                                 \
        return fmi3OK;                                                                          \
    }
#define NO_SETTER(F, T, CTYPE)                                                                  \
    fmi3Status F(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const CTYPE v[],      \
                 size_t nv) {                                                                   \
        (void)v;                                                                                \
        BEGIN(F, MASK_fmi3Set);                                                                 \
        if (check_n(inst, #F, n, nv)) return fmi3Error;                                         \
        for (size_t k = 0; k < n; k++)                                                          \
            if (check_vr3(inst, #F, vr[k], T)) return fmi3Error;                                 \
        return fmi3OK;                                                                          \
    }

NO_GETTER(fmi3GetFloat32, 'f', fmi3Float32)
NO_GETTER(fmi3GetInt8, '1', fmi3Int8)
NO_GETTER(fmi3GetUInt8, '2', fmi3UInt8)
NO_GETTER(fmi3GetInt16, '3', fmi3Int16)
NO_GETTER(fmi3GetUInt16, '4', fmi3UInt16)
NO_GETTER(fmi3GetUInt32, '5', fmi3UInt32)
NO_GETTER(fmi3GetInt64, '6', fmi3Int64)
NO_GETTER(fmi3GetUInt64, '7', fmi3UInt64)
NO_GETTER(fmi3GetString, 'S', fmi3String)
NO_SETTER(fmi3SetFloat32, 'f', fmi3Float32)
NO_SETTER(fmi3SetInt8, '1', fmi3Int8)
NO_SETTER(fmi3SetUInt8, '2', fmi3UInt8)
NO_SETTER(fmi3SetInt16, '3', fmi3Int16)
NO_SETTER(fmi3SetUInt16, '4', fmi3UInt16)
NO_SETTER(fmi3SetUInt32, '5', fmi3UInt32)
NO_SETTER(fmi3SetInt64, '6', fmi3Int64)
NO_SETTER(fmi3SetUInt64, '7', fmi3UInt64)
NO_SETTER(fmi3SetString, 'S', fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[],
                         fmi3Binary v[], size_t nv) {
    (void)sizes;
    (void)v;
    BEGIN(fmi3GetBinary, MASK_fmi3Get);
    if (check_n(inst, "fmi3GetBinary", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3GetBinary", vr[k], 'Y')) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary v[], size_t nv) {
    (void)sizes;
    (void)v;
    BEGIN(fmi3SetBinary, MASK_fmi3Set);
    if (check_n(inst, "fmi3SetBinary", n, nv)) return fmi3Error;
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3SetBinary", vr[k], 'Y')) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock v[]) {
    (void)v;
    BEGIN(fmi3GetClock, MASK_fmi3Get);
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3GetClock", vr[k], 'C')) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[]) {
    (void)v;
    BEGIN(fmi3SetClock, MASK_fmi3Set);
    for (size_t k = 0; k < n; k++)
        if (check_vr3(inst, "fmi3SetClock", vr[k], 'C')) return fmi3Error;
    return fmi3OK;
}

/* ---- FMU state (the bodies are glue.c's, shared with FMI 2.0) ------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) {
    BEGIN(fmi3GetFMUState, MASK_fmi3FMUState);
    return (fmi3Status)get_fmu_state(inst, "fmi3GetFMUState", s);
}
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    BEGIN(fmi3SetFMUState, MASK_fmi3FMUState);
    return (fmi3Status)set_fmu_state(inst, "fmi3SetFMUState", s);
}
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    BEGIN(fmi3FreeFMUState, MASK_fmi3FMUState);
    return (fmi3Status)free_fmu_state(inst, "fmi3FreeFMUState", s);
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *n) {
    BEGIN(fmi3SerializedFMUStateSize, MASK_fmi3FMUState);
    return (fmi3Status)serialized_fmu_state_size(inst, "fmi3SerializedFMUStateSize", s, n);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n) {
    BEGIN(fmi3SerializeFMUState, MASK_fmi3FMUState);
    return (fmi3Status)serialize_fmu_state(inst, "fmi3SerializeFMUState", s, b, n);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s) {
    BEGIN(fmi3DeserializeFMUState, MASK_fmi3FMUState);
    return (fmi3Status)deserialize_fmu_state(inst, "fmi3DeserializeFMUState", b, n, s);
}

/* ---- what this FMU does not offer (its capability flags say so) ------------------------------ */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr;
    (void)n;
    UNSUPPORTED(fmi3GetNumberOfVariableDependencies, MASK_fmi3Dependencies,
                "providesPerElementDependencies is false");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent, size_t ei[],
                                       fmi3ValueReference independents[], size_t eii[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent;
    (void)ei;
    (void)independents;
    (void)eii;
    (void)kinds;
    (void)n;
    UNSUPPORTED(fmi3GetVariableDependencies, MASK_fmi3Dependencies, "providesPerElementDependencies is false");
}
#ifdef MODEL_N_KNOWNS /* the model offers partial derivatives (glue.c) */
/* nSeed and nSensitivity as the value references ask (check_n's words) */
static int check_seed(ModelInstance *inst, const char *function, size_t ns, size_t want_s,
                      size_t nsens, size_t want_sens) {
    const char *what = ns != want_s ? "nSeed" : "nSensitivity";
    size_t n = ns != want_s ? ns : nsens, want = ns != want_s ? want_s : want_sens;
    if (ns == want_s && nsens == want_sens) return 0;
    log_message(inst, Error, "%s: %s: %s = %lu, but the value references name %lu scalars: %s must "
                "be %lu", inst->name, function, what, (unsigned long)n, (unsigned long)want, what,
                (unsigned long)want);
    return 1;
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                        size_t ns, fmi3Float64 sens[], size_t nsens) {
    BEGIN(fmi3GetDirectionalDerivative, MASK_fmi3GetDerivative);
    if (check_seed(inst, "fmi3GetDirectionalDerivative", ns, nk, nsens, nu)) return fmi3Error;
    return (fmi3Status)partial_derivatives(inst, "fmi3GetDirectionalDerivative", 0, u, nu, k, nk, seed,
                                           sens);
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                    size_t ns, fmi3Float64 sens[], size_t nsens) {
    BEGIN(fmi3GetAdjointDerivative, MASK_fmi3GetDerivative);
    if (check_seed(inst, "fmi3GetAdjointDerivative", ns, nu, nsens, nk)) return fmi3Error;
    return (fmi3Status)partial_derivatives(inst, "fmi3GetAdjointDerivative", 1, u, nu, k, nk, seed, sens);
}
#else
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                        size_t ns, fmi3Float64 sens[], size_t nsens) {
    (void)u;
    (void)nu;
    (void)k;
    (void)nk;
    (void)seed;
    (void)ns;
    (void)sens;
    (void)nsens;
    UNSUPPORTED(fmi3GetDirectionalDerivative, MASK_fmi3GetDerivative, "providesDirectionalDerivatives is false");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                    size_t ns, fmi3Float64 sens[], size_t nsens) {
    (void)u;
    (void)nu;
    (void)k;
    (void)nk;
    (void)seed;
    (void)ns;
    (void)sens;
    (void)nsens;
    UNSUPPORTED(fmi3GetAdjointDerivative, MASK_fmi3GetDerivative, "providesAdjointDerivatives is false");
}
#endif
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 v[], size_t nv) {
    (void)vr;
    (void)n;
    (void)orders;
    (void)v;
    (void)nv;
    UNSUPPORTED(fmi3GetOutputDerivatives, MASK_fmi3GetOutputDerivatives, "maxOutputDerivativeOrder is 0");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    UNSUPPORTED(fmi3EnterConfigurationMode, MASK_fmi3EnterConfigurationMode,
                "the FMU has no structural parameters");
}

#define NO_CLOCKS(F, MASK)                                                           \
    ModelInstance *inst = (ModelInstance *)c;                                        \
    if (!inst) return fmi3Error;                                                     \
    if (!allowed_state(inst, #F, MASK)) return fmi3Error;                            \
    if (n == 0) return fmi3OK;                                                       \
    REFUSE("%s: %s: no variable has value reference %u (the FMU has no clocks)", inst->name, #F, \
           (unsigned)vr[0])

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)intervals;
    (void)q;
    NO_CLOCKS(fmi3GetIntervalDecimal, MASK_fmi3Get);
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier q[]) {
    (void)counters;
    (void)resolutions;
    (void)q;
    NO_CLOCKS(fmi3GetIntervalFraction, MASK_fmi3Get);
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)shifts;
    NO_CLOCKS(fmi3GetShiftDecimal, MASK_fmi3Get);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)counters;
    (void)resolutions;
    NO_CLOCKS(fmi3GetShiftFraction, MASK_fmi3Get);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)intervals;
    NO_CLOCKS(fmi3SetIntervalDecimal, MASK_fmi3Set);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)counters;
    (void)resolutions;
    NO_CLOCKS(fmi3SetIntervalFraction, MASK_fmi3Set);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)shifts;
    NO_CLOCKS(fmi3SetShiftDecimal, MASK_fmi3Set);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)counters;
    (void)resolutions;
    NO_CLOCKS(fmi3SetShiftFraction, MASK_fmi3Set);
}

/* ---- functions of states this FMU never enters (configuration mode's exit, step mode
 * from event mode, model partitions): refused in every state -------------------------------- */

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    BEGIN(fmi3ExitConfigurationMode, MASK_fmi3Never);
    return fmi3Error;
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    BEGIN(fmi3EvaluateDiscreteStates, MASK_fmi3Never);
    return fmi3Error;
}
fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    BEGIN(fmi3EnterStepMode, MASK_fmi3Never); /* entered from event mode only */
    return fmi3Error;
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t) {
    (void)clock;
    (void)t;
    BEGIN(fmi3ActivateModelPartition, MASK_fmi3Never);
    return fmi3Error;
}

/* ---- Model Exchange (HAS_MODEL_EXCHANGE; the bodies are glue.c's, shared with FMI 2.0).
 * fmi3EnterEventMode and fmi3UpdateDiscreteStates also belong to co-simulation with event
 * mode, which these FMUs do not have: a co-simulation instance is refused by its state. ---- */

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    BEGIN(fmi3EnterEventMode, MASK_fmi3EnterEventMode);
    inst->state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *next) {
    BEGIN(fmi3UpdateDiscreteStates, MASK_fmi3UpdateDiscreteStates);
    /* no events: nothing discrete, no time event (a NULL out-argument is not written) */
    if (needUpdate) *needUpdate = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (nominalsChanged) *nominalsChanged = fmi3False;
    if (valuesChanged) *valuesChanged = fmi3False;
    if (nextDefined) *nextDefined = fmi3False;
    if (next) *next = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    BEGIN_ME(fmi3EnterContinuousTimeMode, MASK_fmi3EnterContinuousTimeMode);
    inst->state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noPrior, fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminate) {
    (void)noPrior;
    BEGIN_ME(fmi3CompletedIntegratorStep, MASK_fmi3CompletedIntegratorStep);
    int stop = completed_integrator_step(inst);
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminate) *terminate = stop ? fmi3True : fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    BEGIN_ME(fmi3SetTime, MASK_fmi3SetTime);
    inst->time = time;
    inst->dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    BEGIN_ME(fmi3SetContinuousStates, MASK_fmi3SetContinuousStates);
    return (fmi3Status)set_continuous_states(inst, "fmi3SetContinuousStates", x, n);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t n) {
    BEGIN_ME(fmi3GetContinuousStateDerivatives, MASK_fmi3GetContinuousStateDerivatives);
    return (fmi3Status)get_state_derivatives(inst, "fmi3GetContinuousStateDerivatives", dx, n);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n) {
    (void)z;
    BEGIN_ME(fmi3GetEventIndicators, MASK_fmi3GetEventIndicators);
    return (fmi3Status)get_event_indicators(inst, "fmi3GetEventIndicators", n);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    BEGIN_ME(fmi3GetContinuousStates, MASK_fmi3GetContinuousStates);
    return (fmi3Status)get_continuous_states(inst, "fmi3GetContinuousStates", x, n);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    BEGIN_ME(fmi3GetNominalsOfContinuousStates, MASK_fmi3GetNominalsOfContinuousStates);
    return (fmi3Status)get_state_nominals(inst, "fmi3GetNominalsOfContinuousStates", x, n);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    BEGIN_ME(fmi3GetNumberOfEventIndicators, MASK_fmi3GetNumberOf);
    if (!n) REFUSE("%s: fmi3GetNumberOfEventIndicators: nEventIndicators is NULL", inst->name);
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    BEGIN_ME(fmi3GetNumberOfContinuousStates, MASK_fmi3GetNumberOf);
    if (!n) REFUSE("%s: fmi3GetNumberOfContinuousStates: nContinuousStates is NULL", inst->name);
    *n = N_STATES;
    return fmi3OK;
}

/* ---- stepping ---------------------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noPrior,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noPrior;
    ModelInstance *inst = (ModelInstance *)c;
    if (!inst) return fmi3Error;
    /* no events, never an early return; the out-arguments are set on every return */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->time;
    if (!allowed_state(inst, "fmi3DoStep", MASK_fmi3DoStep)) return fmi3Error;
    Status status = do_step(inst, t, h);
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->time; /* t + h, or t after a discard */
    /* after a discarded step the FMU cannot go on (unless the host sets an earlier FMU state) */
    if (terminateSimulation) *terminateSimulation = status == Discard ? fmi3True : fmi3False;
    return (fmi3Status)status;
}
