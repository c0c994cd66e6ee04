/* The reduced finger + slider + DC-motor model and its held-voltage integrator, in C.
 *
 * A line-by-line port of fmu_src/model.py (ReducedModel, HeldVoltageIntegrator), the one
 * home of the equations: the same operations in the same order, so that the native FMUs
 * give the Python FMUs' numbers to the last bit. No FMI in here, and no C99 complex
 * arithmetic (the C compiler of Visual Studio has none): complex numbers are a struct
 * with CPython's own formulas for products, quotients and exp.
 */
#ifndef FINGER_MODEL_H
#define FINGER_MODEL_H
#include "visibility.h"

#include "config.h" /* FINGER_PARAMETERS_FIELDS: FingerParameters of fmu_src/model.py */
INTERNAL_BEGIN

/* Parameters in FingerParameters' field order (fmu_src/model.py) */
typedef struct {
    FINGER_PARAMETERS_FIELDS
} FingerParameters;

/* Constants of the reduced equation M''(th) th'' + Phi(th, w) = tau_a and of eq. (17) */
typedef struct {
    FingerParameters p;
    double rho, n, A0, A1, ga, gb, ks, Jm, Bm, a, b, c;
} ReducedModel;

void reduced_model_init(ReducedModel *m, const FingerParameters *p);
void inertia_and_bias(const ReducedModel *m, double th, double w, double *M, double *Phi);
/* M'', dM''/dth, Phi, dPhi/dth, dPhi/dw */
void model_terms(const ReducedModel *m, double th, double w, double out[5]);
double acceleration(const ReducedModel *m, double th, double w, double tau);
double tendon_tension(const ReducedModel *m, double th, double w, double tau);
double equilibrium_torque(const ReducedModel *m, double th);
double voltage_for_torque(const ReducedModel *m, double tau, double w);
/* d tau_a/dt [N.m/s], eq. (17) */
double torque_rate(const ReducedModel *m, double w, double tau, double E);

/* The plant's outputs in FINGER_OUTPUTS order: theta1, omega1, tau_a, theta2 = rho*theta1,
 * current = tau_a/Kt, tendon_tension, slider_x = r1*theta1 */
#define FINGER_OUTPUTS 7
/* Analytic partial derivatives of the state equations f (eq. 18: theta1', omega1', tau_a')
 * and of the outputs g, with respect to the state x = (theta1, omega1, tau_a) and the
 * input u = E; units: those of the row over those of the column */
typedef struct {
    double dfdx[3][3]; /* f_i by x_j */
    double dfdu[3];    /* f_i by E */
    double dgdx[FINGER_OUTPUTS][3];
    double dgdu[FINGER_OUTPUTS];
} FingerJacobian;
/* The partial derivatives at the state x (derived from the equations, not by differences) */
void finger_jacobian(const ReducedModel *m, const double x[3], FingerJacobian *jac);

/* ETDRK4 over an interval with the voltage held; max_substep as in Python */
typedef struct {
    const ReducedModel *model;
    double max_substep;
    /* the linear part of the last start (law 2 predicts several voltages from one) */
    int have_last;
    double last_th, last_w, last_h;
    int nsub;
    double hs, J11, J12, M0, Phi0;
    double F[12][4];
} HeldVoltageIntegrator;

void integrator_init(HeldVoltageIntegrator *it, const ReducedModel *m, double max_substep);
long integrator_substeps(const HeldVoltageIntegrator *it, double h);
/* x = (theta1, omega1, tau_a), advanced by h seconds with E held */
void integrator_step(HeldVoltageIntegrator *it, double x[3], double E, double h);
/* (d theta1, d omega1)/dE after one substep of the linear part; returns 0 if h is more
 * than one substep */
int integrator_voltage_gain(HeldVoltageIntegrator *it, const double x[3], double h, double out[2]);

INTERNAL_END
#endif
