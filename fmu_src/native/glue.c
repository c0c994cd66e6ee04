/* The part of the FMI glue that FMI 2.0 and FMI 3.0 share (glue.h), driven by the variable
 * table of config.h: the variable table itself, logging categories, the allowed-state
 * check, Python's float repr, value references, types, causalities and bounds, the dirty
 * flag, leaving initialization mode and a communication step. Every message has the words
 * of the Python twins (fmu_src/slaves.py); function names carry the glue's prefix.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "glue.h"

const VarInfo VARS[N_VARS] = VAR_TABLE;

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

int allowed_state(ModelInstance *inst, const char *function, int mask) {
    if (inst->state & mask) return 1;
    log_message(inst, Error, "%s: %s is not allowed in state %s", inst->name, function,
                state_name(inst->state));
    return 0;
}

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

const char *violation(int vr, double v, char *buf, size_t len) {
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

void reset_values(ModelInstance *inst) {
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

int check_vr(ModelInstance *inst, const char *function, unsigned vr, char t) {
    if (vr == 0 || vr >= N_VARS) { /* row 0 of the table is a placeholder */
        log_message(inst, Error, "%s: %s: no variable has value reference %u", inst->name, function, vr);
        return 1;
    }
    if (VARS[vr].type != t) {
        log_message(inst, Error, "%s: %s: %s (value reference %u) is of type %s, not %s", inst->name,
                    function, VARS[vr].name, vr, type_name(VARS[vr].type), type_name(t));
        return 1;
    }
    return 0;
}

int check_settable(ModelInstance *inst, const char *function, unsigned vr, double value) {
    const VarInfo *v = &VARS[vr];
    if (v->causality == 'o' || v->causality == 'l') {
        log_message(inst, Error, "%s: %s: %s is %s: it cannot be set", inst->name, function, v->name,
                    v->causality == 'o' ? "an output" : "calculated by the FMU");
        return 1;
    }
    /* Model Exchange: an input in event and continuous-time mode, a tunable parameter in
     * event mode only */
    int mask = v->causality == 'i' ? (Instantiated | InitializationMode | StepComplete | ME_MODES)
               : v->variability == 't' ? (Instantiated | InitializationMode | StepComplete | EventMode)
                                       : (Instantiated | InitializationMode);
    if (!(inst->state & mask)) {
        if (v->causality == 'p' && v->variability == 'f' && (inst->state & (StepComplete | ME_MODES)))
            log_message(inst, Error, "%s: %s: parameter %s is fixed: it cannot be set in state %s (only "
                        "before %sExitInitializationMode)", inst->name, function, v->name,
                        state_name(inst->state), GLUE_PREFIX);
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

void refresh(ModelInstance *inst) {
    if (inst->dirty) {
        calculate_values(inst);
        inst->dirty = 0;
    }
}

Status set_debug_logging(ModelInstance *inst, const char *function, int on, size_t n,
                         const char *const categories[]) {
    unsigned bits = 0;
    if (n == 0) bits = (1u << N_LOG_CATEGORIES) - 1u;
    for (size_t k = 0; k < n; k++) {
        int found = -1;
        for (int j = 0; j < N_LOG_CATEGORIES; j++)
            if (categories && categories[k] && strcmp(categories[k], LOG_CATEGORY[j]) == 0) found = j;
        if (found < 0) {
            log_message(inst, Error, "%s: %s: unknown log category '%s' (known: %s)", inst->name, function,
                        categories && categories[k] ? categories[k] : "(null)", LOG_CATEGORY_LIST);
            return Error;
        }
        bits |= 1u << found;
    }
    if (on) inst->log_enabled |= bits;
    else inst->log_enabled &= ~bits;
    return OK;
}

Status exit_initialization(ModelInstance *inst) {
    char msg[512];
    if (invalid_parameter(inst, msg, sizeof msg)) {
        inst->state = ErrorState;
        log_message(inst, Error, "%s: %s", inst->name, msg);
        return Error;
    }
    if (model_initialize(inst) != OK) {
        inst->state = ErrorState;
        return Error;
    }
    inst->state = inst->model_exchange ? EventMode : StepComplete;
    inst->dirty = 1;
    return OK;
}

/* math.isclose(t, expected, rel_tol=1e-9, abs_tol=1e-9*max(h, 1e-300)), as the Python twin */
static int time_matches(double t, double expected, double h) {
    double d = fabs(t - expected), rel = 1e-9 * fmax(fabs(t), fabs(expected));
    double abs_tol = 1e-9 * fmax(h, 1e-300);
    return t == expected || d <= fmax(rel, abs_tol);
}

Status do_step(ModelInstance *inst, double t, double h) {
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
    return status;
}

/* ---- Model Exchange --------------------------------------------------------------------------- */

int check_model_exchange(ModelInstance *inst, const char *function) {
    if (inst->model_exchange) return 0;
    log_message(inst, Error, "%s: %s is a Model Exchange function, but the instance was instantiated "
                "for co-simulation", inst->name, function);
    return 1;
}

static int check_nx(ModelInstance *inst, const char *function, size_t nx) {
    if (nx == N_STATES) return 0;
    log_message(inst, Error, "%s: %s: %u continuous states given, the FMU has %d", inst->name, function,
                (unsigned)nx, N_STATES);
    return 1;
}

Status get_continuous_states(ModelInstance *inst, const char *function, double x[], size_t nx) {
    if (check_nx(inst, function, nx)) return Error;
#if N_STATES > 0
    static const int state_vr[N_STATES] = STATE_VRS;
    refresh(inst); /* in initialization mode: the start state from the parameters */
    for (int k = 0; k < N_STATES; k++) x[k] = inst->r[state_vr[k]];
#else
    (void)x;
#endif
    return OK;
}

Status set_continuous_states(ModelInstance *inst, const char *function, const double x[], size_t nx) {
    if (check_nx(inst, function, nx)) return Error;
#if N_STATES > 0
    model_set_states(inst, x);
#else
    (void)x;
#endif
    inst->dirty = 1;
    return OK;
}

Status get_state_derivatives(ModelInstance *inst, const char *function, double dx[], size_t nx) {
    if (check_nx(inst, function, nx)) return Error;
#if N_STATES > 0
    model_get_derivatives(inst, dx);
#else
    (void)dx;
#endif
    return OK;
}

Status get_state_nominals(ModelInstance *inst, const char *function, double nominal[], size_t nx) {
    if (check_nx(inst, function, nx)) return Error;
#if N_STATES > 0
    static const double nominals[N_STATES] = STATE_NOMINALS;
    for (int k = 0; k < N_STATES; k++) nominal[k] = nominals[k];
#else
    (void)nominal;
#endif
    return OK;
}

Status get_event_indicators(ModelInstance *inst, const char *function, size_t nz) {
    if (nz == 0) return OK;
    log_message(inst, Error, "%s: %s: %u event indicators asked for, the FMU has none", inst->name,
                function, (unsigned)nz);
    return Error;
}

int completed_integrator_step(ModelInstance *inst) {
#if N_STATES > 0
    return model_completed_integrator_step(inst) == Discard;
#else
    (void)inst;
    return 0;
#endif
}
