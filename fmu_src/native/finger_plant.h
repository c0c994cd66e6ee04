/* The plant's own data in a ModelInstance (model.h) */
#ifndef FINGER_PLANT_H
#define FINGER_PLANT_H
#include "visibility.h"
#include "finger_model.h"
INTERNAL_BEGIN

typedef struct {
    ReducedModel model;
    HeldVoltageIntegrator integrator;
    double x[3];     /* theta1, omega1, tau_a */
    int initialized; /* x and model are set (after fmi2ExitInitializationMode) */
    int slack;       /* the tendon is slack now (one warning per episode) */
} ModelData;
INTERNAL_END
#endif
