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

/* The plant offers partial derivatives (model_jacobian of model.h), with respect to these
 * knowns: the continuous states and the input */
#define MODEL_N_KNOWNS 4
#define MODEL_KNOWNS {VR_theta1, VR_omega1, VR_tau_a, VR_E}
INTERNAL_END
#endif
