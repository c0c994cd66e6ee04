/* The controller's own data in a ModelInstance (model.h) */
#ifndef BACKSTEPPING_CONTROLLER_H
#define BACKSTEPPING_CONTROLLER_H
#include "visibility.h"
#include "backstepping.h"
INTERNAL_BEGIN

typedef struct {
    ReducedModel model; /* the controller's own copy of the plant */
    ControllerGains gains;
    ReferenceSettings reference;
    SampledLaw law;
    int initialized; /* after fmi2ExitInitializationMode */
    int saturated;   /* E is at the limit now (one warning per episode) */
    int warned_step; /* a step other than Ts was warned about */
} ModelData;
INTERNAL_END
#endif
