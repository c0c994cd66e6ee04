/* FingerPlantNative: the plant's equations behind the generic FMI glue (model.h).
 *
 * The Python twin is FingerPlant in fmu_src/slaves.py; the equations and the integrator
 * are in finger_model.c, ported from fmu_src/model.py. Value references come from
 * config.h, which the build writes from fmu_src/contract.py.
 */
#include <math.h>
#include <string.h>

#include "model.h"
#include "finger_parameters.h"

/* The model and the start state from the parameters as set now */
static void build(const ModelInstance *inst, ReducedModel *m, double x[3]) {
    FingerParameters p = finger_parameters(inst);
    reduced_model_init(m, &p);
    double th0 = inst->r[VR_theta1_start];
    x[0] = th0;
    x[1] = inst->r[VR_omega1_start];
    x[2] = inst->i[VR_start_at_equilibrium] ? equilibrium_torque(m, th0) : 0.0;
}

void model_relink(ModelData *d) { d->integrator.model = &d->model; }

void model_unlink(ModelData *d) { d->integrator.model = NULL; }

void model_reset(ModelInstance *inst) {
    inst->data.initialized = 0;
    inst->data.slack = 0;
}

Status model_initialize(ModelInstance *inst) {
    ModelData *d = &inst->data;
    char a[32], b[32];
    if (fabs(inst->r[VR_theta1_start]) > inst->r[VR_theta1_limit]) {
        log_message(inst, Error, "%s: " MSG_start_beyond_limit, inst->name,
                    repr_double(inst->r[VR_theta1_start], a), repr_double(inst->r[VR_theta1_limit], b));
        return Error;
    }
    build(inst, &d->model, d->x);
    integrator_init(&d->integrator, &d->model, MAX_SUBSTEP);
    d->initialized = 1;
    double T = tendon_tension(&d->model, d->x[0], d->x[1], d->x[2]);
    d->slack = T < 0.0;
    if (d->slack)
        log_message(inst, Warning, MSG_slack_at_start, T, inst->time);
    return OK;
}

void calculate_values(ModelInstance *inst) {
    ModelData *d = &inst->data;
    ReducedModel m0;
    double x0[3];
    const ReducedModel *m = &d->model;
    const double *x = d->x;
    if (!d->initialized) { /* initialization mode: from the start parameters */
        char msg[256];
        if (invalid_parameter(inst, msg, sizeof msg)) {
            inst->r[VR_theta1] = inst->r[VR_omega1] = inst->r[VR_tau_a] = inst->r[VR_theta2] = NAN;
            inst->r[VR_current] = inst->r[VR_tendon_tension] = inst->r[VR_slider_x] = NAN;
            inst->r[VR_der_theta1] = inst->r[VR_der_omega1] = inst->r[VR_der_tau_a] = NAN;
            return;
        }
        build(inst, &m0, x0);
        m = &m0;
        x = x0;
    }
    inst->r[VR_theta1] = x[0];
    inst->r[VR_omega1] = x[1];
    inst->r[VR_tau_a] = x[2];
    inst->r[VR_theta2] = (m->p.r1 / m->p.r2) * x[0];
    inst->r[VR_current] = x[2] / m->p.Kt;
    inst->r[VR_tendon_tension] = tendon_tension(m, x[0], x[1], x[2]);
    inst->r[VR_slider_x] = m->p.r1 * x[0];
    /* the state derivatives (Model Exchange), with the input E as set */
    inst->r[VR_der_theta1] = x[1];
    inst->r[VR_der_omega1] = acceleration(m, x[0], x[1], x[2]);
    inst->r[VR_der_tau_a] = torque_rate(m, x[1], x[2], inst->r[VR_E]);
}

/* ---- Model Exchange: the host's integrator moves x ---------------------------------------- */

void model_set_states(ModelInstance *inst, const double x[]) {
    memcpy(inst->data.x, x, 3 * sizeof(double));
}

void model_get_derivatives(ModelInstance *inst, double dx[]) {
    calculate_values(inst);
    dx[0] = inst->r[VR_der_theta1];
    dx[1] = inst->r[VR_der_omega1];
    dx[2] = inst->r[VR_der_tau_a];
}

Status model_completed_integrator_step(ModelInstance *inst) {
    ModelData *d = &inst->data;
    char a[32], b[32], c[32], e[32];
    const double *x = d->x, lim = inst->r[VR_theta1_limit];
    int finite = isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2]);
    if (!finite || fabs(x[0]) > lim) {
        log_message(inst, Discard, "%s at t = %.6g s: theta1 = %s rad, omega1 = %s rad/s, "
                    "tau_a = %s N.m (|theta1| %s theta1_limit = %s rad): the simulation should "
                    "terminate", finite ? "joint limit reached" : "plant diverged", inst->time,
                    repr_double(x[0], a), repr_double(x[1], b), repr_double(x[2], c),
                    finite ? "beyond" : "bound", repr_double(lim, e));
        return Discard;
    }
    double T = tendon_tension(&d->model, x[0], x[1], x[2]);
    if (T < 0.0 && !d->slack)
        log_message(inst, Warning, MSG_slack, T, inst->time);
    d->slack = T < 0.0;
    return OK;
}

Status model_do_step(ModelInstance *inst, double t, double h) {
    ModelData *d = &inst->data;
    char a[32], b[32], c[32], e[32], f[32];
    long nsub = integrator_substeps(&d->integrator, h);
    if (nsub > MAX_SUBSTEPS) {
        log_message(inst, Discard, "%s: " MSG_too_many_substeps, inst->name, repr_double(h, a), nsub,
                    MAX_SUBSTEPS, GLUE_PREFIX, MAX_SUBSTEPS * MAX_SUBSTEP, repr_double(inst->time, b));
        return Discard;
    }
    double x[3] = {d->x[0], d->x[1], d->x[2]}, E = inst->r[VR_E];
    double t_end = t + h, lim = inst->r[VR_theta1_limit];
    integrator_step(&d->integrator, x, E, h);
    int finite = isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2]);
    if (!finite || fabs(x[0]) > lim) {
        /* a finite state past the limit is the joint's stop, not a divergence */
        log_message(inst, Discard, finite ? MSG_joint_limit : MSG_diverged, t_end,
                    repr_double(x[0], a), repr_double(x[1], b), repr_double(x[2], c),
                    repr_double(lim, e), repr_double(E, f));
        return Discard;
    }
    memcpy(d->x, x, sizeof x);
    double T = tendon_tension(&d->model, x[0], x[1], x[2]);
    if (T < 0.0 && !d->slack)
        log_message(inst, Warning, MSG_slack, T, t_end);
    d->slack = T < 0.0;
    return OK;
}

/* ---- partial derivatives (model.h): finger_jacobian mapped onto the value references ------ */

/* g_rows below names every output of the contract (model_jacobian writes every output's row):
 * a compile-time check (C99) that the contract's outputs are FINGER_OUTPUTS in number */
typedef char finger_outputs_are_the_contracts[(N_OUTPUTS == FINGER_OUTPUTS) ? 1 : -1];

Status model_jacobian(ModelInstance *inst, double jac[N_VARS][MODEL_N_KNOWNS]) {
    static const int f_rows[3] = {VR_der_theta1, VR_der_omega1, VR_der_tau_a};
    static const int g_rows[FINGER_OUTPUTS] = {VR_theta1, VR_omega1, VR_tau_a, VR_theta2,
                                               VR_current, VR_tendon_tension, VR_slider_x};
    ModelData *d = &inst->data;
    ReducedModel m0;
    double x0[3];
    const ReducedModel *m = &d->model;
    const double *x = d->x;
    FingerJacobian J;
    if (!d->initialized) { /* initialization mode: at the start state of the parameters */
        char msg[256];
        if (invalid_parameter(inst, msg, sizeof msg)) { /* NaN, as the outputs (calculate_values) */
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < MODEL_N_KNOWNS; j++) jac[f_rows[i]][j] = NAN;
            for (int i = 0; i < FINGER_OUTPUTS; i++)
                for (int j = 0; j < MODEL_N_KNOWNS; j++) jac[g_rows[i]][j] = NAN;
            log_message(inst, Warning, "%s: the partial derivatives are NaN: %s", inst->name, msg);
            return Warning;
        }
        build(inst, &m0, x0);
        m = &m0;
        x = x0;
    }
    finger_jacobian(m, x, &J);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) jac[f_rows[i]][j] = J.dfdx[i][j];
        jac[f_rows[i]][3] = J.dfdu[i];
    }
    for (int i = 0; i < FINGER_OUTPUTS; i++) {
        for (int j = 0; j < 3; j++) jac[g_rows[i]][j] = J.dgdx[i][j];
        jac[g_rows[i]][3] = J.dgdu[i];
    }
    return OK;
}
