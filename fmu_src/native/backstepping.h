/* The backstepping control laws, in C: a port of the references, backstepping_terms,
 * paper_law, SampledLaw and limit of fmu_src/model.py, in the same operations and the
 * same order, so the native controller gives the Python controller's numbers to the bit. */
#ifndef BACKSTEPPING_H
#define BACKSTEPPING_H
#include "visibility.h"
#include "finger_model.h"
INTERNAL_BEGIN

/* The codes LAW_PAPER, LAW_SAMPLED (model.Law) and REFERENCE_EXTERNAL, _STEP, _CUBIC
 * (model.ReferenceKind), and the fields of these two structs (ControllerGains and
 * ReferenceSettings of fmu_src/model.py, in their order): config.h */

typedef struct {
    CONTROLLER_GAINS_FIELDS /* lam, k1, k2 [1/s], Ts [s], E_max [V] */
} ControllerGains;

typedef struct {
    REFERENCE_SETTINGS_FIELDS /* kind; step_amplitude [rad], step_time [s], cubic_a2 [rad/s^2],
                                 cubic_a3 [rad/s^3] */
} ReferenceSettings;

typedef struct {
    double theta, dtheta, ddtheta, dddtheta; /* rad, rad/s, rad/s^2, rad/s^3 */
} Reference;

typedef struct {
    double e, s, x3d, eta, dx3d; /* rad, rad/s, N.m, N.m, N.m/s */
} BacksteppingTerms;

typedef struct {
    const ReducedModel *model;
    ControllerGains gains;
    HeldVoltageIntegrator integrator; /* the plant's method, one substep over Ts */
    double decay;                     /* exp(-k1*Ts) */
} SampledLaw;

Reference reference(const ReferenceSettings *s, double t, Reference external);
Reference reference_ahead(const ReferenceSettings *s, double t, Reference ref, double dt);
BacksteppingTerms backstepping_terms(const ReducedModel *m, const ControllerGains *g,
                                     const double x[3], Reference ref);
double paper_law(const ReducedModel *m, const ControllerGains *g, BacksteppingTerms bt,
                 const double x[3]);
void sampled_law_init(SampledLaw *law, const ReducedModel *m, const ControllerGains *g);
double sampled_law_voltage(SampledLaw *law, const double x[3], BacksteppingTerms bt,
                           Reference ref_next);
/* law is LAW_PAPER or LAW_SAMPLED */
double demanded_voltage(int law, const ReducedModel *m, const ControllerGains *g, SampledLaw *sampled,
                        const double x[3], BacksteppingTerms bt, const ReferenceSettings *s,
                        double t, Reference ref);
double limit_voltage(double E, double E_max);
INTERNAL_END
#endif
