/* A Model Exchange FMU written apart from this project, for the tests: the first-order lag
 *     dy/dt = (u - y)/T,   y(0) = y0,
 * with input u (vr 0), state and output y (vr 1), its derivative (vr 2) and parameters T
 * (vr 3), y0 (vr 4). With u held over [t, t + h]: y(t + h) = u + (y(t) - u)*exp(-h/T). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    double v[5]; /* u, y, dy/dt, T, y0 */
    double time;
} Lag;

#define STUB(F, ...)                                                                 \
    fmi2Status F(__VA_ARGS__) { return fmi2Error; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)name; (void)guid; (void)res; (void)cb; (void)vis; (void)log;
    if (type != fmi2ModelExchange) return NULL;
    Lag *l = calloc(1, sizeof(Lag));
    if (l) { l->v[3] = 0.5; l->v[4] = 1.0; }
    return l;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0, fmi2Boolean d,
                               fmi2Real e) {
    (void)a; (void)b; (void)d; (void)e;
    ((Lag *)c)->time = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lag *l = c;
    l->v[1] = l->v[4];
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Lag *l = c;
    l->v[2] = (l->v[0] - l->v[1]) / l->v[3];
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 4) return fmi2Error;
        v[i] = l->v[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Lag *l = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 4 || vr[i] == 1 || vr[i] == 2) return fmi2Error;
        l->v[vr[i]] = v[i];
    }
    return fmi2OK;
}
STUB(fmi2GetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
STUB(fmi2GetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
STUB(fmi2GetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
STUB(fmi2SetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
STUB(fmi2SetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
STUB(fmi2SetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
STUB(fmi2GetFMUstate, fmi2Component c, fmi2FMUstate *s)
STUB(fmi2SetFMUstate, fmi2Component c, fmi2FMUstate s)
STUB(fmi2FreeFMUstate, fmi2Component c, fmi2FMUstate *s)
STUB(fmi2SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t *n)
STUB(fmi2SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
STUB(fmi2DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
STUB(fmi2GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference u[], size_t nu,
     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) {
    (void)c;
    memset(e, 0, sizeof *e);
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean p, fmi2Boolean *e, fmi2Boolean *t) {
    (void)c; (void)p;
    *e = fmi2False;
    *t = fmi2False;
    return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Lag *)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    if (n != 1) return fmi2Error;
    ((Lag *)c)->v[1] = x[0];
    return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Lag *l = c;
    if (n != 1) return fmi2Error;
    dx[0] = (l->v[0] - l->v[1]) / l->v[3];
    return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    (void)c; (void)z;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    if (n != 1) return fmi2Error;
    x[0] = ((Lag *)c)->v[1];
    return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    (void)c;
    if (n != 1) return fmi2Error;
    x[0] = 1.0;
    return fmi2OK;
}
