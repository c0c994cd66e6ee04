/* The backstepping control laws: see backstepping.h; every expression as in
 * fmu_src/model.py. */
#include "backstepping.h"

#include <math.h>

static Reference ref4(double a, double b, double c, double d) {
    Reference r;
    r.theta = a;
    r.dtheta = b;
    r.ddtheta = c;
    r.dddtheta = d;
    return r;
}

Reference reference(const ReferenceSettings *s, double t, Reference external) {
    if (s->kind == REFERENCE_STEP) {
        double scale = fabs(s->step_time) > 1.0 ? fabs(s->step_time) : 1.0;
        int on = t >= s->step_time - 1e-12 * scale;
        return ref4(on ? s->step_amplitude : 0.0, 0.0, 0.0, 0.0);
    }
    if (s->kind == REFERENCE_CUBIC) {
        double a2 = s->cubic_a2, a3 = s->cubic_a3; /* rad/s^2, rad/s^3 */
        return ref4(a2 * t * t + a3 * t * t * t, 2.0 * a2 * t + 3.0 * a3 * t * t,
                    2.0 * a2 + 6.0 * a3 * t, 6.0 * a3);
    }
    return external;
}

Reference reference_ahead(const ReferenceSettings *s, double t, Reference ref, double dt) {
    if (s->kind == REFERENCE_STEP || s->kind == REFERENCE_CUBIC) return reference(s, t + dt, ref);
    double th = ref.theta, d1 = ref.dtheta, d2 = ref.ddtheta, d3 = ref.dddtheta;
    return ref4(th + dt * (d1 + dt * (d2 / 2.0 + dt * d3 / 6.0)), d1 + dt * (d2 + dt * d3 / 2.0),
                d2 + dt * d3, d3);
}

BacksteppingTerms backstepping_terms(const ReducedModel *m, const ControllerGains *g,
                                     const double x[3], Reference ref) {
    double th = x[0], w = x[1], tau = x[2], lam = g->lam, k1 = g->k1, t5[5];
    model_terms(m, th, w, t5);
    double M = t5[0], dM = t5[1], Phi = t5[2], dPhi_dth = t5[3], dPhi_dw = t5[4];
    double e = th - ref.theta;                    /* rad */
    double de = w - ref.dtheta;                   /* rad/s */
    double s = de + lam * e;                      /* rad/s */
    double v = ref.ddtheta - lam * de - k1 * s;   /* rad/s^2, desired acceleration */
    double x3d = M * v + Phi;                     /* N.m */
    /* derivative along the trajectory */
    double dw = (tau - Phi) / M;                  /* rad/s^2 */
    double dde = dw - ref.ddtheta;                /* rad/s^2 */
    double ds = dde + lam * de;                   /* rad/s^2 */
    double dv = ref.dddtheta - lam * dde - k1 * ds; /* rad/s^3 */
    BacksteppingTerms bt;
    bt.e = e;
    bt.s = s;
    bt.x3d = x3d;
    bt.eta = tau - x3d;
    bt.dx3d = dM * w * v + M * dv + dPhi_dth * w + dPhi_dw * dw; /* N.m/s */
    return bt;
}

double paper_law(const ReducedModel *m, const ControllerGains *g, BacksteppingTerms bt,
                 const double x[3]) {
    const FingerParameters *p = &m->p;
    double th = x[0], w = x[1], tau = x[2], t5[5];
    model_terms(m, th, w, t5);
    double M = t5[0];
    double u = bt.dx3d - g->k2 * bt.eta - bt.s / M; /* N.m/s */
    return (p->L / p->Kt) * ((p->Ra / p->L) * tau + m->b * w + u);
}

void sampled_law_init(SampledLaw *law, const ReducedModel *m, const ControllerGains *g) {
    law->model = m;
    law->gains = *g;
    integrator_init(&law->integrator, m, g->Ts);
    law->decay = exp(-g->k1 * g->Ts);
}

static double s_after(SampledLaw *law, const double x[3], double E, Reference ref_next) {
    double y[3] = {x[0], x[1], x[2]};
    integrator_step(&law->integrator, y, E, law->gains.Ts);
    return (y[1] - ref_next.dtheta) + law->gains.lam * (y[0] - ref_next.theta);
}

double sampled_law_voltage(SampledLaw *law, const double x[3], BacksteppingTerms bt,
                           Reference ref_next) {
    double target = law->decay * bt.s;                           /* rad/s */
    double E0 = voltage_for_torque(law->model, bt.x3d, x[1]);    /* V, quasi-static guess */
    double s0 = s_after(law, x, E0, ref_next);
    double dg[2];
    integrator_voltage_gain(&law->integrator, x, law->gains.Ts, dg);
    double gain = dg[1] + law->gains.lam * dg[0];                /* rad/s per V, linear part */
    if (!(gain > 0.0 && isfinite(gain) && isfinite(s0))) return E0;
    double E1 = E0 + (target - s0) / gain;
    if (fabs(E1 - E0) <= 1e-12 * (fabs(E0) > 1.0 ? fabs(E0) : 1.0)) return E1;
    /* secant steps through the last two predictions (see SampledLaw in model.py) */
    double Ea = E0, sa = s0, Eb = E1, E = E1;
    for (int k = 0; k < 2; k++) {
        double sb = s_after(law, x, Eb, ref_next);
        double slope = (sb - sa) / (Eb - Ea);                    /* rad/s per V */
        if (!(slope > 0.0 && isfinite(slope))) return Eb;
        E = Eb + (target - sb) / slope;
        if (fabs(E - Eb) <= 3e-3 * fabs(Eb - Ea)) return E;
        Ea = Eb;
        sa = sb;
        Eb = E;
    }
    return E;
}

double demanded_voltage(int law, const ReducedModel *m, const ControllerGains *g, SampledLaw *sampled,
                        const double x[3], BacksteppingTerms bt, const ReferenceSettings *s,
                        double t, Reference ref) {
    if (law == LAW_PAPER) return paper_law(m, g, bt, x);
    return sampled_law_voltage(sampled, x, bt, reference_ahead(s, t, ref, g->Ts));
}

/* Python's max(-E_max, min(E_max, E)): min and max keep their first argument on ties and
 * NaN, and so does this */
double limit_voltage(double E, double E_max) {
    double m = E < E_max ? E : E_max;
    return m > -E_max ? m : -E_max;
}
