/* What the FMI 2.0 and FMI 3.0 glues (fmi2_glue.c, fmi3_glue.c) share, in glue.c.
 *
 * The state machine's checks, value-reference and type checks, bounds, the dirty flag,
 * logging categories, fmi*ExitInitializationMode and fmi*DoStep: written once, with the
 * words of the Python twins. Each glue supplies only what differs between the versions:
 * the prefix of its function names, the words for its states and its type names.
 */
#ifndef GLUE_H
#define GLUE_H
#include "visibility.h"

#include <stddef.h>

#include "model.h"
INTERNAL_BEGIN

#define ME_MODES (EventMode | ContinuousTimeMode) /* Model Exchange's states (FMI 2.0 and 3.0) */

/* ---- provided by each glue ------------------------------------------------------------------ */
/* GLUE_PREFIX, "fmi2" or "fmi3": model.h */
/* The words of each state by ModelState bit: config.h's STATE_NAMES_fmi2 or _fmi3 */
extern const char *const STATE_NAMES[N_MODEL_STATES];
/* The FMI type name of a VarInfo type code ('R': "Real" or "Float64") */
const char *type_name(char t);

/* ---- the start of an FMI function (the glue defines GLUE_ERROR, fmi2Error or fmi3Error,
 * before it includes this header); F: the function, MASK: its MASK_fmi* of config.h -------- */
#ifdef GLUE_ERROR
/* The call is refused: nothing changes, the host learns why */
#define REFUSE(...)                                                                  \
    do {                                                                             \
        log_message(inst, Error, __VA_ARGS__);                                       \
        return GLUE_ERROR;                                                           \
    } while (0)

#define BEGIN(F, MASK)                                                               \
    ModelInstance *inst = (ModelInstance *)c;                                        \
    if (!inst) return GLUE_ERROR;                                                    \
    if (!allowed_state(inst, #F, MASK)) return GLUE_ERROR

/* BEGIN, for a function of Model Exchange only: refused on a co-simulation instance in
 * any state */
#define BEGIN_ME(F, MASK)                                                            \
    ModelInstance *inst = (ModelInstance *)c;                                        \
    if (!inst) return GLUE_ERROR;                                                    \
    if (check_model_exchange(inst, #F) || !allowed_state(inst, #F, MASK)) return GLUE_ERROR

/* The body of a function this FMU does not offer (its capability flags say so: WHY) */
#define UNSUPPORTED(F, MASK, WHY)                                                    \
    BEGIN(F, MASK);                                                                  \
    REFUSE("%s: %s is not supported (%s)", inst->name, #F, WHY)
#endif

/* ---- provided by glue.c --------------------------------------------------------------------- */
/* The words for a state ("step complete", "step mode") */
const char *state_name(ModelState s);
/* 1 when the instance is in one of the states of mask; else log "F is not allowed in state S" */
int allowed_state(ModelInstance *inst, const char *function, int mask);
/* What is wrong with value v for variable vr ("must be > 0"), or NULL */
const char *violation(int vr, double v, char *buf, size_t len);
/* Every variable to its start value, the clock to 0, state instantiated */
void reset_values(ModelInstance *inst);
/* 0 when vr names a variable of type t; else log why and return 1 */
int check_vr(ModelInstance *inst, const char *function, unsigned vr, char t);
/* 0 when value may be written to variable vr now; else log why and return 1 */
int check_settable(ModelInstance *inst, const char *function, unsigned vr, double value);
/* Outputs up to date (calculate_values when something changed) */
void refresh(ModelInstance *inst);
/* Enable or disable the named log categories (n = 0: all); Error for an unknown name */
Status set_debug_logging(ModelInstance *inst, const char *function, int on, size_t n,
                         const char *const categories[]);
/* Check the parameters and initialize the model: OK (state step complete, or event mode for
 * Model Exchange), or Error (state error) */
Status exit_initialization(ModelInstance *inst);
/* Check the arguments and inputs and step the model from t by h: OK or Warning (state step
 * complete, clock at t + h), or Discard (state step failed, nothing changed) */
Status do_step(ModelInstance *inst, double t, double h);

/* ---- Model Exchange (HAS_MODEL_EXCHANGE: the model file has N_STATES continuous states) --
 * The same in both versions; function: the caller's name, for the messages. */
/* 0 when the instance was instantiated for Model Exchange; else log why and return 1 */
int check_model_exchange(ModelInstance *inst, const char *function);
/* x[] = the continuous states (in initialization mode: the start state) */
Status get_continuous_states(ModelInstance *inst, const char *function, double x[], size_t nx);
Status set_continuous_states(ModelInstance *inst, const char *function, const double x[], size_t nx);
/* dx[] = their derivatives at the current states, inputs and time */
Status get_state_derivatives(ModelInstance *inst, const char *function, double dx[], size_t nx);
Status get_state_nominals(ModelInstance *inst, const char *function, double nominal[], size_t nx);
/* The FMU has no event indicators: OK for nz = 0 */
Status get_event_indicators(ModelInstance *inst, const char *function, size_t nz);
/* After an accepted integrator step: 1 when the simulation should terminate (the model
 * diverged), else 0 */
int completed_integrator_step(ModelInstance *inst);

#ifdef MODEL_N_KNOWNS
/* ---- partial derivatives (providesDirectionalDerivative(s), providesAdjointDerivatives):
 * the same in both versions. The unknowns are the outputs and the state derivatives; the
 * knowns the model's MODEL_KNOWNS (its continuous states and inputs; in initialization mode
 * only the inputs: the states are initial unknowns there). adjoint 0: sens = J*seed
 * (nu values); adjoint 1: sens = seed^T*J (nk values). A value reference that is neither
 * is refused in words naming it. */
Status partial_derivatives(ModelInstance *inst, const char *function, int adjoint,
                           const unsigned unknowns[], size_t nu, const unsigned knowns[], size_t nk,
                           const double seed[], double sens[]);
#endif

/* ---- FMU state (canGetAndSetFMUstate, canSerializeFMUstate): the same in both versions;
 * a state is void * (fmi2FMUstate, fmi3FMUState), function: the caller's name. Allowed
 * where the glue's masks say; a pointer that is not one of inst's states is refused. */
/* *state NULL: a new state; else one of inst's states, overwritten */
Status get_fmu_state(ModelInstance *inst, const char *function, void **state);
/* Everything back as it was when the state was taken, the state machine's state too */
Status set_fmu_state(ModelInstance *inst, const char *function, void *state);
/* state or *state NULL: nothing to do; else *state freed and set to NULL (state itself one of
 * inst's states, as fmusim passes it: retired, OK, kept until free_all_fmu_states; given
 * again, or used as a state, it is refused in words) */
Status free_fmu_state(ModelInstance *inst, const char *function, void **state);
Status serialized_fmu_state_size(ModelInstance *inst, const char *function, void *state, size_t *n);
Status serialize_fmu_state(ModelInstance *inst, const char *function, void *state, unsigned char bytes[],
                           size_t n);
/* Bytes of serialize_fmu_state (of this FMU, this build, unchanged, and with values a host
 * could have set: past initialization every parameter within its bound or codes) into a
 * state, as get */
Status deserialize_fmu_state(ModelInstance *inst, const char *function, const unsigned char bytes[],
                             size_t n, void **state);
/* Every state of inst, the retired ones too (fmi*FreeInstance) */
void free_all_fmu_states(ModelInstance *inst);

INTERNAL_END
#endif
