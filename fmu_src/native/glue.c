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

/* A message of status Warning, Discard, Error or Fatal always reaches the host, whatever
 * loggingOn and the categories say (as the Reference FMUs); the others (status OK: what the
 * FMU did) only in an enabled category */
void log_message(ModelInstance *inst, Status status, const char *fmt, ...) {
    int cat = category_of(status);
    if (!inst->logger) return;
    if (status == OK && !(inst->log_enabled & (1u << cat)) && !(inst->log_enabled & (1u << LOG_ALL)))
        return;
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->logger(inst->env, inst->name, status, LOG_CATEGORY[cat], buf);
}

const char *state_name(ModelState s) {
    for (int k = 1; k < N_MODEL_STATES; k++)
        if ((int)s == 1 << k) return STATE_NAMES[k];
    return STATE_NAMES[0]; /* start and end */
}

int allowed_state(ModelInstance *inst, const char *function, int mask) {
    if (inst->state & mask) return 1;
    log_message(inst, Error, "%s: " MSG_not_allowed, inst->name, function, state_name(inst->state));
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
        snprintf(buf, len, MSG_unknown_code, info->codes);
        return buf;
    }
    if (isnan(v) || (isinf(v) && !((info->flags & VAR_ALLOW_INF) && v > 0.0))) {
        if (!(isinf(v) && (info->flags & VAR_HAS_MIN) && v < 0.0)) return MSG_not_finite;
    }
    if (info->flags & VAR_HAS_MIN) {
        if ((info->flags & VAR_MIN_STRICT) ? !(v > info->min) : !(v >= info->min)) {
            snprintf(buf, len, (info->flags & VAR_MIN_STRICT) ? MSG_above : MSG_at_least, info->min);
            return buf;
        }
    }
    if ((info->flags & VAR_HAS_MAX) && !(v <= info->max)) {
        snprintf(buf, len, MSG_at_most, info->max);
        return buf;
    }
    return NULL;
}

/* Variable vr's value in the arrays r, i (an instance's or a snapshot's) as text */
static void value_text(const double r[], const int i[], int vr, char buf[32]) {
    if (VARS[vr].type == 'R') repr_double(r[vr], buf);
    else snprintf(buf, 32, "%d", i[vr]);
}

int invalid_parameter(const ModelInstance *inst, char *msg, size_t len) {
    for (int vr = 0; vr < N_VARS; vr++) {
        char why[256], value[32];
        if (VARS[vr].causality != 'p' || VARS[vr].type == 'B') continue;
        double v = VARS[vr].type == 'R' ? inst->r[vr] : (double)inst->i[vr];
        const char *problem = violation(vr, v, why, sizeof why);
        if (problem) {
            value_text(inst->r, inst->i, vr, value);
            snprintf(msg, len, MSG_parameter_value, VARS[vr].name, value, problem);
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
        log_message(inst, Error, "%s: " MSG_no_variable, inst->name, function, vr);
        return 1;
    }
    if (VARS[vr].type != t) {
        log_message(inst, Error, "%s: " MSG_wrong_type, inst->name, function, VARS[vr].name, vr,
                    type_name(VARS[vr].type), type_name(t));
        return 1;
    }
    return 0;
}

int check_settable(ModelInstance *inst, const char *function, unsigned vr, double value) {
    const VarInfo *v = &VARS[vr];
    if (v->causality == 'o' || v->causality == 'l') {
        log_message(inst, Error, "%s: " MSG_not_settable, inst->name, function, v->name,
                    v->causality == 'o' ? "an output" : "calculated by the FMU");
        return 1;
    }
    int mask = v->causality == 'i' ? MASK_SET_INPUT : v->variability == 't' ? MASK_SET_TUNABLE
                                                                           : MASK_SET_FIXED;
    if (!(inst->state & mask)) {
        if (v->causality == 'p' && v->variability == 'f' && (inst->state & (StepComplete | ME_MODES)))
            log_message(inst, Error, "%s: " MSG_fixed_parameter, inst->name, function, v->name,
                        state_name(inst->state), GLUE_PREFIX);
        else
            log_message(inst, Error, "%s: " MSG_not_settable_now, inst->name, function, v->name,
                        state_name(inst->state));
        return 1;
    }
    if (v->causality == 'p' && (inst->state & (StepComplete | ME_MODES))) { /* a tunable one */
        char why[256], text[32];
        const char *problem = violation((int)vr, value, why, sizeof why);
        if (problem) {
            if (v->type == 'R') repr_double(value, text);
            else snprintf(text, sizeof text, "%d", (int)value);
            log_message(inst, Error, "%s: " MSG_set_parameter, inst->name, function, v->name, text,
                        problem);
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
        log_message(inst, Error, "%s: " MSG_step_size, inst->name, repr_double(h, a));
        status = Discard;
    } else if (!time_matches(t, inst->time, h)) {
        log_message(inst, Error, "%s: " MSG_step_time, inst->name, repr_double(t, a),
                    repr_double(inst->time, b));
        status = Discard;
    } else {
        for (int vr = 0; vr < N_VARS && status == OK; vr++) {
            char why[256], unit[40] = "";
            if (VARS[vr].causality != 'i' || VARS[vr].type != 'R') continue;
            if (violation(vr, inst->r[vr], why, sizeof why)) {
                if (*VARS[vr].unit) snprintf(unit, sizeof unit, " %s", VARS[vr].unit);
                log_message(inst, Error, "%s: " MSG_bad_input, inst->name, VARS[vr].name,
                            repr_double(inst->r[vr], a), unit, repr_double(t, b));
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

/* ---- FMU state --------------------------------------------------------------------------------
 * A state is a copy of all that defines the instance's future: the values, the clock, the
 * state machine's state, the dirty flag, the last step's status, the interface and the
 * model's data (whose pointers point into the data itself: model_relink points them at the
 * instance's own after a copy). Not in it: the instance name, the logger, the log
 * categories (the host's settings).
 *
 * Each state is kept in a list of its instance: a pointer is used only when it is found
 * there, so a host that passes something else (fmusim passes the state itself to
 * fmi2FreeFMUstate, not its address) is refused in words, never dereferenced blindly.
 * A state freed so (given itself) cannot have the host's variable set to NULL: it is not
 * freed but retired, kept in a second list until fmi*FreeInstance, so that the stale
 * pointer the host still holds names no new state (the address is not reused) and is
 * refused in words when it is given again.
 *
 * A state holds no heap address: the model data's pointers are NULL in it (model_unlink)
 * and set relinks them (model_relink). So the same state has the same bytes in every
 * instance and process.
 *
 * Serialized: magic "FMUSTATE", format version, layout code, the GUID (instantiation
 * token) of the FMU that made it, the payload's length, the payload (the Snapshot's bytes)
 * and a CRC-32 of all before it; integers little-endian, 4 bytes. The checksum proves the
 * bytes intact, not where they came from: deserialized values are checked as a host's
 * calls would have been (structure_problem, value_problem). */

typedef struct {
    double r[N_VARS];
    int i[N_VARS];
    double time;
    int state; /* ModelState */
    int dirty;
    int last_step;
    int model_exchange;
    ModelData data;
} Snapshot;

#define STATE_MAGIC 0x46535441u /* "FSTA": the first member of every FMU state of this glue */
#define RETIRED_MAGIC 0x46524554u /* "FRET": a state freed while the host kept its address */

typedef struct FMUStateBox {
    unsigned magic;
    const ModelInstance *owner;
    struct FMUStateBox *next; /* the owner's list */
    Snapshot snap;
} FMUStateBox;

/* SER_MAGIC (8 bytes) and SER_VERSION: config.h, from fmu_src/contract.py */
enum { SER_FIXED = 8 + 4 + 4 + 4 + 4 + 4 }; /* magic, version, layout, lengths, crc */

/* The box in list whose address is p, or NULL (p is compared, never read) */
static FMUStateBox *find_in(void *list, const void *p) {
    FMUStateBox *b;
    if (!p) return NULL;
    for (b = (FMUStateBox *)list; b; b = b->next)
        if ((const void *)b == p) return b;
    return NULL;
}

/* The live state of inst whose address is p, or NULL */
static FMUStateBox *find_state(const ModelInstance *inst, const void *p) {
    return find_in(inst->states, p);
}

/* 1 when p is a state of inst retired by free_fmu_state (given itself): a stale pointer */
static int is_retired(const ModelInstance *inst, const void *p) {
    return find_in(inst->retired, p) != NULL;
}

static const char STALE[] = "freed before (fmi*FreeFMUState was given the state itself, so the "
                            "host's variable still holds its address)";

static void take_snapshot(const ModelInstance *inst, Snapshot *s) {
    memcpy(s->r, inst->r, sizeof s->r);
    memcpy(s->i, inst->i, sizeof s->i);
    s->time = inst->time;
    s->state = (int)inst->state;
    s->dirty = inst->dirty;
    s->last_step = inst->last_step;
    s->model_exchange = inst->model_exchange;
    memcpy(&s->data, &inst->data, sizeof s->data);
    model_unlink(&s->data);
}

static void restore_snapshot(ModelInstance *inst, const Snapshot *s) {
    memcpy(inst->r, s->r, sizeof inst->r);
    memcpy(inst->i, s->i, sizeof inst->i);
    inst->time = s->time;
    inst->state = (ModelState)s->state;
    inst->dirty = s->dirty;
    inst->last_step = s->last_step;
    memcpy(&inst->data, &s->data, sizeof inst->data);
    model_relink(&inst->data);
}

/* A new state in inst's list (zeroed), or NULL when out of memory */
static FMUStateBox *new_state(ModelInstance *inst) {
    FMUStateBox *b = calloc(1, sizeof(FMUStateBox));
    if (!b) return NULL;
    b->magic = STATE_MAGIC;
    b->owner = inst;
    b->next = (FMUStateBox *)inst->states;
    inst->states = b;
    return b;
}

/* *state on input: NULL (a new state is made) or a state of inst (overwritten); else NULL
 * and a message */
static FMUStateBox *state_to_write(ModelInstance *inst, const char *function, void **state) {
    FMUStateBox *b;
    if (!state) {
        log_message(inst, Error, "%s: %s: FMUstate is NULL (the address of an FMU state variable is "
                    "needed)", inst->name, function);
        return NULL;
    }
    if (!*state) {
        b = new_state(inst);
        if (!b) log_message(inst, Error, "%s: %s: out of memory", inst->name, function);
        return b;
    }
    b = find_state(inst, *state);
    if (!b && is_retired(inst, *state))
        log_message(inst, Error, "%s: %s: *FMUstate is an FMU state %s", inst->name, function, STALE);
    else if (!b)
        log_message(inst, Error, "%s: %s: *FMUstate is neither NULL nor an FMU state of this instance",
                    inst->name, function);
    return b;
}

static FMUStateBox *state_to_read(ModelInstance *inst, const char *function, const void *state) {
    FMUStateBox *b = find_state(inst, state);
    if (!b && is_retired(inst, state))
        log_message(inst, Error, "%s: %s: the FMUstate is an FMU state %s", inst->name, function, STALE);
    else if (!b)
        log_message(inst, Error, "%s: %s: %s", inst->name, function,
                    state ? "the FMUstate is not an FMU state of this instance"
                          : "the FMUstate is NULL");
    return b;
}

Status get_fmu_state(ModelInstance *inst, const char *function, void **state) {
    FMUStateBox *b = state_to_write(inst, function, state);
    if (!b) return Error;
    take_snapshot(inst, &b->snap);
    *state = b;
    return OK;
}

Status set_fmu_state(ModelInstance *inst, const char *function, void *state) {
    char a[32];
    FMUStateBox *b = state_to_read(inst, function, state);
    if (!b) return Error;
    restore_snapshot(inst, &b->snap);
    log_message(inst, OK, "%s: %s: back to t = %s (state %s)", inst->name, function,
                repr_double(inst->time, a), state_name(inst->state));
    return OK;
}

/* Take b out of inst's list of live states */
static void unlist_state(ModelInstance *inst, FMUStateBox *b) {
    FMUStateBox **link = (FMUStateBox **)&inst->states;
    while (*link != b) link = &(*link)->next;
    *link = b->next;
}

Status free_fmu_state(ModelInstance *inst, const char *function, void **state) {
    FMUStateBox *b;
    if (!state) return OK; /* nothing to free */
    b = find_state(inst, state);
    if (b) { /* the state itself where its address belongs: fmusim passes it so. OK (fmusim
              * stops on any other status), said where loggingOn allows; retired, not freed:
              * the host's variable still holds the address, which must not name a new state */
        unlist_state(inst, b);
        memset(&b->snap, 0, sizeof b->snap);
        b->magic = RETIRED_MAGIC;
        b->next = (FMUStateBox *)inst->retired;
        inst->retired = b;
        log_message(inst, OK, "%s: %s: given an FMU state itself where the address of one belongs "
                    "(FMI: a pointer to the state variable): freed, but the host's variable could not "
                    "be set to NULL", inst->name, function);
        return OK;
    }
    if (is_retired(inst, state)) { /* that stale pointer again: never read through it */
        log_message(inst, Error, "%s: %s: given an FMU state %s: not freed again", inst->name,
                    function, STALE);
        return Error;
    }
    if (!*state) return OK;
    b = find_state(inst, *state);
    if (!b) {
        if (is_retired(inst, *state))
            log_message(inst, Error, "%s: %s: *FMUstate is an FMU state %s: not freed again",
                        inst->name, function, STALE);
        else
            log_message(inst, Error, "%s: %s: *FMUstate is not an FMU state of this instance: not "
                        "freed", inst->name, function);
        return Error;
    }
    unlist_state(inst, b);
    b->magic = 0;
    free(b);
    *state = NULL;
    return OK;
}

static void free_list(void *list) {
    FMUStateBox *b = (FMUStateBox *)list, *next;
    for (; b; b = next) {
        next = b->next;
        b->magic = 0;
        free(b);
    }
}

void free_all_fmu_states(ModelInstance *inst) {
    free_list(inst->states);
    free_list(inst->retired);
    inst->states = NULL;
    inst->retired = NULL;
}

/* CRC-32 (IEEE 802.3, as zlib's crc32) of n bytes, continuing crc */
static unsigned long crc32_update(unsigned long crc, const unsigned char *p, size_t n) {
    crc = ~crc & 0xFFFFFFFFul;
    while (n--) {
        crc ^= *p++;
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320ul & (0ul - (crc & 1ul)));
    }
    return ~crc & 0xFFFFFFFFul;
}

/* What the payload's bytes mean on this build: its sizes and byte order (FNV-1a) */
static unsigned long layout_code(void) {
    const unsigned one = 1u;
    const unsigned long parts[] = {sizeof(Snapshot), sizeof(ModelData), sizeof(double), sizeof(int),
                                   sizeof(void *), N_VARS, *(const unsigned char *)&one};
    unsigned long h = 2166136261ul;
    for (size_t k = 0; k < sizeof parts / sizeof parts[0]; k++) {
        for (int j = 0; j < 4; j++) {
            h ^= (parts[k] >> (8 * j)) & 0xFFul;
            h = (h * 16777619ul) & 0xFFFFFFFFul;
        }
    }
    return h;
}

static void put_u32(unsigned char *p, unsigned long v) {
    for (int j = 0; j < 4; j++) p[j] = (unsigned char)((v >> (8 * j)) & 0xFFu);
}

static unsigned long get_u32(const unsigned char *p) {
    unsigned long v = 0;
    for (int j = 3; j >= 0; j--) v = (v << 8) | p[j];
    return v;
}

static size_t guid_length(void) { return sizeof MODEL_GUID - 1; }

static size_t serialized_size(void) { return SER_FIXED + guid_length() + sizeof(Snapshot); }

Status serialized_fmu_state_size(ModelInstance *inst, const char *function, void *state, size_t *n) {
    if (!state_to_read(inst, function, state)) return Error;
    if (!n) {
        log_message(inst, Error, "%s: %s: size is NULL", inst->name, function);
        return Error;
    }
    *n = serialized_size();
    return OK;
}

Status serialize_fmu_state(ModelInstance *inst, const char *function, void *state, unsigned char bytes[],
                           size_t n) {
    const FMUStateBox *b = state_to_read(inst, function, state);
    size_t need = serialized_size(), g = guid_length(), at = 0;
    if (!b) return Error;
    if (!bytes || n < need) {
        log_message(inst, Error, "%s: %s: the buffer has %lu bytes, the FMU state needs %lu "
                    "(SerializedFMUstateSize)", inst->name, function, (unsigned long)(bytes ? n : 0),
                    (unsigned long)need);
        return Error;
    }
    memcpy(bytes, SER_MAGIC, 8);
    at = 8;
    put_u32(bytes + at, SER_VERSION);
    put_u32(bytes + at + 4, layout_code());
    put_u32(bytes + at + 8, (unsigned long)g);
    at += 12;
    memcpy(bytes + at, MODEL_GUID, g);
    at += g;
    put_u32(bytes + at, (unsigned long)sizeof(Snapshot));
    at += 4;
    memcpy(bytes + at, &b->snap, sizeof(Snapshot)); /* no addresses: every box's are unlinked */
    at += sizeof(Snapshot);
    put_u32(bytes + at, crc32_update(0, bytes, at));
    return OK;
}

/* A GUID read from bytes, for a message: at most 64 characters, non-printable ones as '?' */
static const char *guid_text(const unsigned char *p, size_t len, char buf[72]) {
    size_t k, m = len > 64 ? 64 : len;
    for (k = 0; k < m; k++) buf[k] = p[k] >= 32 && p[k] < 127 ? (char)p[k] : '?';
    if (len > m) buf[k++] = '.', buf[k++] = '.', buf[k++] = '.';
    buf[k] = '\0';
    return buf;
}

/* What is wrong with the structure of a deserialized snapshot, or NULL */
static const char *structure_problem(const ModelInstance *inst, const Snapshot *s) {
    const int states = Instantiated | InitializationMode | StepComplete | StepFailed | Terminated |
                       ErrorState | EventMode | ContinuousTimeMode;
    if (s->state <= 0 || (s->state & (s->state - 1)) != 0 || !(s->state & states))
        return "its state machine state is not one of the FMU's";
    if (s->model_exchange != inst->model_exchange)
        return s->model_exchange ? "it is of a Model Exchange instance, this one is for co-simulation"
                                 : "it is of a co-simulation instance, this one is for Model Exchange";
    if ((s->state & (EventMode | ContinuousTimeMode)) && !s->model_exchange)
        return "a co-simulation instance in a Model Exchange state";
    if ((s->state & (StepComplete | StepFailed)) && s->model_exchange)
        return "a Model Exchange instance in a co-simulation state";
    if (s->dirty != 0 && s->dirty != 1) return "its dirty flag is neither 0 nor 1";
    if (s->last_step < OK || s->last_step > Fatal) return "its last step status is not a status";
    return NULL;
}

/* The states past initialization: there every parameter passed exit's check (a tunable one
 * is checked when set in step or event mode), so one outside its bound or codes cannot come
 * from a host's legal calls. Not checked in instantiated and initialization mode (a value
 * may be invalid there until exit refuses it) nor in the error state (where exit refused it:
 * only reset, free or another state leave it). */
#define STATES_PAST_INITIALIZATION (StepComplete | StepFailed | Terminated | ME_MODES)

/* The first value of a deserialized snapshot that no host could have set legally, as
 * "the state sets parameter m1 = -1.0, which must be > 0" into msg; or 0 when there is none.
 * A Boolean parameter or input is 0 or 1 (fmi*SetBoolean stores so); past initialization
 * every Real and Integer parameter is within its bound or codes (violation, as exit's
 * invalid_parameter). Inputs' bounds are not checked: a host may set an input out of its
 * bound (the step refuses it, with Discard). */
static int value_problem(const Snapshot *s, char *msg, size_t len) {
    for (int vr = 1; vr < N_VARS; vr++) {
        const VarInfo *v = &VARS[vr];
        char why[256], text[32];
        const char *problem = NULL;
        if (v->causality != 'p' && !(v->causality == 'i' && v->type == 'B')) continue;
        if (v->type == 'B') {
            if (s->i[vr] != 0 && s->i[vr] != 1) problem = "is not a Boolean (0 or 1)";
        } else if (s->state & STATES_PAST_INITIALIZATION) {
            problem = violation(vr, v->type == 'R' ? s->r[vr] : (double)s->i[vr], why, sizeof why);
        }
        if (problem) {
            value_text(s->r, s->i, vr, text);
            snprintf(msg, len, "the state sets %s %s = %s, which %s", v->causality == 'p' ? "parameter"
                     : "input", v->name, text, problem);
            return 1;
        }
    }
    return 0;
}

Status deserialize_fmu_state(ModelInstance *inst, const char *function, const unsigned char bytes[],
                             size_t n, void **state) {
    char a[72];
    unsigned long nb = (unsigned long)n, expected = (unsigned long)serialized_size();
    size_t g, plen, total;
    if (!state) {
        log_message(inst, Error, "%s: %s: FMUstate is NULL (the address of an FMU state variable is "
                    "needed)", inst->name, function);
        return Error;
    }
    if (!bytes && n > 0) {
        log_message(inst, Error, "%s: %s: serializedState is NULL", inst->name, function);
        return Error;
    }
    if (n < 8 || memcmp(bytes, SER_MAGIC, 8) != 0) {
        log_message(inst, Error, "%s: %s: " MSG_state_magic, inst->name, function, nb);
        return Error;
    }
    if (n < SER_FIXED) {
        log_message(inst, Error, "%s: %s: truncated: size %lu, expected %lu", inst->name, function, nb,
                    expected);
        return Error;
    }
    g = (size_t)get_u32(bytes + 16);
    plen = g <= n - SER_FIXED ? (size_t)get_u32(bytes + 20 + g) : 0;
    if (g > n - SER_FIXED || plen > n - SER_FIXED - g) {
        log_message(inst, Error, "%s: %s: truncated: size %lu, expected %lu", inst->name, function, nb,
                    expected);
        return Error;
    }
    total = SER_FIXED + g + plen;
    if (total != n) {
        log_message(inst, Error, "%s: %s: %lu bytes after the FMU state: size %lu, expected %lu",
                    inst->name, function, (unsigned long)(n - total), nb, (unsigned long)total);
        return Error;
    }
    if (crc32_update(0, bytes, n - 4) != get_u32(bytes + n - 4)) {
        log_message(inst, Error, "%s: %s: " MSG_state_checksum, inst->name, function, nb);
        return Error;
    }
    if (get_u32(bytes + 8) != SER_VERSION) {
        log_message(inst, Error, "%s: %s: " MSG_state_version, inst->name, function, get_u32(bytes + 8),
                    SER_VERSION);
        return Error;
    }
    if (g != guid_length() || memcmp(bytes + 20, MODEL_GUID, g) != 0) {
        log_message(inst, Error, "%s: %s: made by FMU %s, this is %s", inst->name, function,
                    guid_text(bytes + 20, g, a), MODEL_GUID);
        return Error;
    }
    if (get_u32(bytes + 12) != layout_code()) {
        log_message(inst, Error, "%s: %s: made by a build of this FMU with another data layout "
                    "(layout %08lx, this build %08lx)", inst->name, function, get_u32(bytes + 12),
                    layout_code());
        return Error;
    }
    if (plen != sizeof(Snapshot)) {
        log_message(inst, Error, "%s: %s: payload size %lu, expected %lu", inst->name, function,
                    (unsigned long)plen, (unsigned long)sizeof(Snapshot));
        return Error;
    }
    Snapshot snap;
    char why[512];
    memcpy(&snap, bytes + 24 + g, sizeof snap);
    model_unlink(&snap.data); /* addresses in hand-made bytes are never kept */
    const char *problem = structure_problem(inst, &snap);
    if (problem) {
        log_message(inst, Error, "%s: %s: not a state this instance can take: %s", inst->name, function,
                    problem);
        return Error;
    }
    if (value_problem(&snap, why, sizeof why)) {
        log_message(inst, Error, "%s: %s: %s (state %s): refused", inst->name, function, why,
                    state_name((ModelState)snap.state));
        return Error;
    }
    FMUStateBox *b = state_to_write(inst, function, state);
    if (!b) return Error;
    memcpy(&b->snap, &snap, sizeof snap);
    *state = b;
    log_message(inst, OK, "%s: %s: an FMU state of t = %s (state %s) read from %lu bytes", inst->name,
                function, repr_double(snap.time, a), state_name((ModelState)snap.state), nb);
    return OK;
}

/* ---- partial derivatives (MODEL_N_KNOWNS: the model file offers model_jacobian) ---------- */
#ifdef MODEL_N_KNOWNS

/* The name of a value reference in messages: the variable's, "time" for FMI 3.0's
 * independent variable, or NULL for none */
static const char *vr_name(unsigned vr) {
    if (vr > 0 && vr < N_VARS) return VARS[vr].name;
    return vr == N_VARS && GLUE_PREFIX[3] == '3' ? "time" : NULL;
}

/* 1 when vr is an output or a state derivative */
static int is_unknown(unsigned vr) {
    if (vr == 0 || vr >= N_VARS) return 0;
    if (VARS[vr].causality == 'o') return 1;
#if N_STATES > 0
    static const int ders[N_STATES] = DERIVATIVE_VRS;
    for (int k = 0; k < N_STATES; k++)
        if ((int)vr == ders[k]) return 1;
#endif
    return 0;
}

/* The column of vr among MODEL_KNOWNS, or -1 when it is no known now */
static int known_column(const ModelInstance *inst, unsigned vr) {
    static const int knowns[MODEL_N_KNOWNS] = MODEL_KNOWNS;
    for (int k = 0; k < MODEL_N_KNOWNS; k++)
        if ((int)vr == knowns[k])
            return inst->state == InitializationMode && VARS[vr].causality != 'i' ? -1 : k;
    return -1;
}

/* The names of the knowns now, "theta1, omega1, tau_a, E", into buf */
static const char *known_names(const ModelInstance *inst, char *buf, size_t len) {
    static const int knowns[MODEL_N_KNOWNS] = MODEL_KNOWNS;
    size_t used = 0;
    buf[0] = '\0';
    for (int k = 0; k < MODEL_N_KNOWNS; k++) {
        if (known_column(inst, (unsigned)knowns[k]) < 0) continue;
        int n = snprintf(buf + used, len - used, "%s%s", used ? ", " : "", VARS[knowns[k]].name);
        if (n < 0 || (size_t)n >= len - used) break;
        used += (size_t)n;
    }
    return buf;
}

/* 0 when every unknown and known is one; else log the first that is not and return 1 */
static int check_partials(ModelInstance *inst, const char *function, const unsigned unknowns[],
                          size_t nu, const unsigned knowns[], size_t nk) {
    char names[256];
    for (size_t i = 0; i < nu; i++) {
        if (is_unknown(unknowns[i])) continue;
        const char *name = vr_name(unknowns[i]);
        if (!name)
            log_message(inst, Error, "%s: " MSG_no_variable " (given as an unknown)", inst->name, function,
                        unknowns[i]);
        else
            log_message(inst, Error, "%s: %s: %s (value reference %u) is no unknown of the partial "
                        "derivatives: those are the outputs and the state derivatives", inst->name,
                        function, name, unknowns[i]);
        return 1;
    }
    for (size_t k = 0; k < nk; k++) {
        if (known_column(inst, knowns[k]) >= 0) continue;
        const char *name = vr_name(knowns[k]);
        if (!name)
            log_message(inst, Error, "%s: " MSG_no_variable " (given as a known)", inst->name, function,
                        knowns[k]);
        else
            log_message(inst, Error, "%s: %s: %s (value reference %u) is no known of the partial "
                        "derivatives in state %s: those are %s: %s%s", inst->name, function, name,
                        knowns[k], state_name(inst->state),
                        inst->state == InitializationMode
                            ? "the inputs (the states are initial unknowns there)"
                            : "the continuous states and the inputs",
                        known_names(inst, names, sizeof names),
                        knowns[k] < N_VARS && VARS[knowns[k]].causality == 'p'
                            ? " (derivatives with respect to parameters are not offered)" : "");
        return 1;
    }
    return 0;
}

Status partial_derivatives(ModelInstance *inst, const char *function, int adjoint,
                           const unsigned unknowns[], size_t nu, const unsigned knowns[], size_t nk,
                           const double seed[], double sens[]) {
    double jac[N_VARS][MODEL_N_KNOWNS];
    size_t nseed = adjoint ? nu : nk, nsens = adjoint ? nk : nu;
    if ((nu && !unknowns) || (nk && !knowns) || (nseed && !seed) || (nsens && !sens)) {
        log_message(inst, Error, "%s: %s: an array argument is NULL", inst->name, function);
        return Error;
    }
    if (check_partials(inst, function, unknowns, nu, knowns, nk)) return Error;
    /* NaN, not zero, in a row the model did not write: a wrong derivative that shows */
    for (int vr = 0; vr < N_VARS; vr++)
        for (int k = 0; k < MODEL_N_KNOWNS; k++) jac[vr][k] = NAN;
    Status status = model_jacobian(inst, jac);
    for (size_t j = 0; j < nsens; j++) sens[j] = 0.0;
    for (size_t i = 0; i < nu; i++)
        for (size_t k = 0; k < nk; k++) {
            double d = jac[unknowns[i]][known_column(inst, knowns[k])];
            if (adjoint)
                sens[k] += seed[i] * d;
            else
                sens[i] += d * seed[k];
        }
    return status;
}
#endif
