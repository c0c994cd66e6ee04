/* BacksteppingControllerNative: the controller's equations behind the generic FMI glue
 * (model.h). The Python twin is BacksteppingController in fmu_src/slaves.py; the laws are
 * in backstepping.c, ported from fmu_src/model.py. E has direct feedthrough: it is made
 * from the inputs at the current communication point. */
#include <math.h>
#include <string.h>

#include "model.h"
#include "finger_parameters.h"

static void setup(ModelInstance *inst, ModelData *d) {
    FingerParameters p = finger_parameters(inst);
    CONTROLLER_GAINS_FROM(&d->gains, inst->r, inst->i);
    REFERENCE_SETTINGS_FROM(&d->reference, inst->r, inst->i);
    reduced_model_init(&d->model, &p);
    sampled_law_init(&d->law, &d->model, &d->gains);
}

void model_relink(ModelData *d) {
    d->law.model = &d->model;
    d->law.integrator.model = &d->model;
}

void model_unlink(ModelData *d) {
    d->law.model = NULL;
    d->law.integrator.model = NULL;
}

void model_reset(ModelInstance *inst) {
    inst->data.initialized = 0;
    inst->data.saturated = 0;
    inst->data.warned_step = 0;
}

Status model_initialize(ModelInstance *inst) {
    setup(inst, &inst->data);
    inst->data.initialized = 1;
    return OK;
}

static void nan_outputs(ModelInstance *inst) {
    inst->r[VR_E] = inst->r[VR_E_demand] = inst->r[VR_theta1_d] = inst->r[VR_e] = NAN;
    inst->r[VR_s] = inst->r[VR_eta] = inst->r[VR_x3d] = NAN;
}

/* All outputs at the current time and inputs (in initialization mode from the parameters
 * as set, without logging: as the Python twin) */
static void outputs_for(ModelInstance *inst, ModelData *d) {
    char a[32], b[32];
    int live = d->initialized;
    static const int sensors[3] = {VR_theta1, VR_omega1, VR_tau_a};
    double x[3] = {inst->r[VR_theta1], inst->r[VR_omega1], inst->r[VR_tau_a]};
    for (int k = 0; k < 3; k++) {
        if (!isfinite(x[k])) {
            if (live)
                log_message(inst, Error, "%s: " MSG_sensor_not_finite, inst->name, VARS[sensors[k]].name,
                            repr_double(x[k], a), repr_double(inst->time, b));
            nan_outputs(inst);
            return;
        }
    }
    Reference none = {0.0, 0.0, 0.0, 0.0}, external = none;
    if (d->reference.kind == REFERENCE_EXTERNAL) {
        external.theta = inst->r[VR_theta1_ref];
        external.dtheta = inst->r[VR_dtheta1_ref];
        external.ddtheta = inst->r[VR_ddtheta1_ref];
        external.dddtheta = inst->r[VR_dddtheta1_ref];
    }
    Reference ref = reference(&d->reference, inst->time, external);
    BacksteppingTerms bt = backstepping_terms(&d->model, &d->gains, x, ref);
    double demand = demanded_voltage(inst->i[VR_law], &d->model, &d->gains, &d->law, x, bt,
                                     &d->reference, inst->time, ref);
    if (!isfinite(demand)) {
        if (live)
            log_message(inst, Error, "%s: " MSG_no_voltage, inst->name, repr_double(inst->time, a),
                        repr_double(demand, b));
        nan_outputs(inst);
        return;
    }
    double limited = limit_voltage(demand, d->gains.E_max);
    int saturated = limited != demand;
    if (saturated && !d->saturated && live)
        log_message(inst, Warning, MSG_voltage_limited, inst->time, demand, repr_double(d->gains.E_max, a));
    if (live) d->saturated = saturated;
    inst->r[VR_E] = limited;
    inst->r[VR_E_demand] = demand;
    inst->r[VR_theta1_d] = ref.theta;
    inst->r[VR_e] = bt.e;
    inst->r[VR_s] = bt.s;
    inst->r[VR_eta] = bt.eta;
    inst->r[VR_x3d] = bt.x3d;
}

void calculate_values(ModelInstance *inst) {
    if (inst->data.initialized) {
        outputs_for(inst, &inst->data);
        return;
    }
    char msg[256];
    if (invalid_parameter(inst, msg, sizeof msg)) { /* reported with name and value at exit */
        nan_outputs(inst);
        return;
    }
    ModelData d; /* initialization mode: from the parameters as set now */
    memset(&d, 0, sizeof d);
    setup(inst, &d);
    outputs_for(inst, &d);
}

Status model_do_step(ModelInstance *inst, double t, double h) {
    ModelData *d = &inst->data;
    char a[32], b[32];
    (void)t;
    double Ts = inst->r[VR_Ts];
    /* math.isclose(h, Ts, rel_tol=1e-9) */
    if (!d->warned_step && !(h == Ts || fabs(h - Ts) <= 1e-9 * fmax(fabs(h), fabs(Ts)))) {
        log_message(inst, Warning, "%s: " MSG_step_not_Ts, inst->name, repr_double(h, a),
                    repr_double(Ts, b));
        d->warned_step = 1;
    }
    return OK;
}
