/* A model with no equations behind the generic FMI glue: outputs stay 0. With the plant's
 * or the controller's variable table it measures the FMI call floor of a native pair
 * (cosim bench, case e0): the glue, the calls and the master, and nothing else. */
#include "model.h"

void model_reset(ModelInstance *inst) { (void)inst; }

void model_relink(ModelData *d) { (void)d; }

void model_unlink(ModelData *d) { (void)d; }

Status model_initialize(ModelInstance *inst) {
    (void)inst;
    return OK;
}

void calculate_values(ModelInstance *inst) {
    for (int vr = 0; vr < N_VARS; vr++)
        if (VARS[vr].causality == 'o') inst->r[vr] = 0.0;
}

Status model_do_step(ModelInstance *inst, double t, double h) {
    (void)inst;
    (void)t;
    (void)h;
    return OK;
}
