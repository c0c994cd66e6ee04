/* The backstepping control laws, in C: a port of the references, backstepping_terms,
 * paper_law, SampledLaw and limit of fmu_src/model.py, in the same operations and the
 * same order, so the native controller gives the Python controller's numbers to the bit. */
#ifndef BACKSTEPPING_H
#define BACKSTEPPING_H
#include "visibility.h"
#include "finger_model.h"
INTERNAL_BEGIN

enum { LAW_PAPER = 1, LAW_SAMPLED = 2 };                            /* model.Law */
enum { REFERENCE_EXTERNAL = 0, REFERENCE_STEP = 1, REFERENCE_CUBIC = 2 }; /* model.ReferenceKind */

typedef struct {
    double lam, k1, k2, Ts, E_max; /* 1/s, 1/s, 1/s, s, V */
} ControllerGains;

typedef struct {
    int kind;
    double step_amplitude, step_time, cubic_a2, cubic_a3; /* rad, s, rad/s^2, rad/s^3 */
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
