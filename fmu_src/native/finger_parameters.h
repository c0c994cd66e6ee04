/* The plant parameters of a native FMU's variables (plant and controller alike: the
 * controller carries its own copy of them under the same names). The fields and which
 * variable each comes from are config.h's FINGER_PARAMETERS_FIELDS and _FROM, written from
 * fmu_src/model.py (FingerParameters) and fmu_src/contract.py. */
#ifndef FINGER_PARAMETERS_H
#define FINGER_PARAMETERS_H
#include "visibility.h"
#include "model.h"
INTERNAL_BEGIN

static FingerParameters finger_parameters(const ModelInstance *inst) {
    FingerParameters p;
    FINGER_PARAMETERS_FROM(&p, inst->r, inst->i);
    return p;
}
INTERNAL_END
#endif
