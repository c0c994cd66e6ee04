/* FingerPlantNative: the finger + slider + DC motor plant as an FMI 2.0 co-simulation
 * FMU in C, with no Python inside.
 *
 * The same model and the same integrator as fmu_src/model.py (ReducedModel and
 * HeldVoltageIntegrator: ETDRK4 with the (omega1, tau_a) Jacobian at the step start as
 * linear part, substeps of at most 5 ms), so both plants agree to rounding. Value
 * references, start values and names come from finger_plant_vars.h, which the build
 * writes from fmu_src/interface.py, the single description of the plant's interface.
 */
#include <complex.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "finger_plant_vars.h"

typedef double complex cplx;

/* ---- reduced model (one home in Python: fmu_src/model.py, ReducedModel) ---------------- */

typedef struct {
    double rho, n, A0, A1, ga, gb, ks, Jm, Bm, a, b, c, ra, r1, r2, Kt;
} Model;

static void model_init(Model *m, const double *r) {
    double m1 = r[VR_m1], m2 = r[VR_m2], l1 = r[VR_l1], l2 = r[VR_l2];
    double c1 = l1 / 2.0, c2 = l2 / 2.0;
    double I1 = m1 * l1 * l1 / 12.0, I2 = m2 * l2 * l2 / 12.0;
    m->rho = r[VR_r1] / r[VR_r2];
    m->n = r[VR_ra] / r[VR_r1];
    m->A0 = m1 * c1 * c1 + I1 + m2 * (l1 * l1 + c2 * c2) + I2
            + 2.0 * m->rho * (m2 * c2 * c2 + I2) + m->rho * m->rho * (m2 * c2 * c2 + I2);
    m->A1 = 2.0 * m2 * l1 * c2 * (1.0 + m->rho);
    m->ga = (m1 * c1 + m2 * l1) * r[VR_g];
    m->gb = (1.0 + m->rho) * m2 * c2 * r[VR_g];
    m->ks = r[VR_k_s1] + m->rho * m->rho * r[VR_k_s2];
    m->Jm = (r[VR_J] + r[VR_m_slider] * r[VR_ra] * r[VR_ra]) / m->n;
    m->Bm = r[VR_B] / m->n;
    m->a = r[VR_Ra] / r[VR_L];
    m->b = r[VR_Kt] * r[VR_Kb] * (r[VR_r1] / r[VR_ra]) / r[VR_L];
    m->c = r[VR_Kt] / r[VR_L];
    m->ra = r[VR_ra];
    m->r1 = r[VR_r1];
    m->r2 = r[VR_r2];
    m->Kt = r[VR_Kt];
}

/* M'' and Phi = C''w + G'' + K'' at (theta1, omega1) */
static void inertia_and_bias(const Model *m, double th, double w, double *M, double *Phi) {
    double Mp = m->A0 + m->A1 * cos(m->rho * th);
    double Cw = -0.5 * m->rho * m->A1 * sin(m->rho * th) * w * w;
    double Gp = m->ga * cos(th) + m->gb * cos((1.0 + m->rho) * th);
    double Kp = m->ks * th;
    *M = m->n * Mp + m->Jm;
    *Phi = m->n * (Cw + Gp + Kp) + m->Bm * w;
}

static double acceleration(const Model *m, double th, double w, double tau) {
    double M, Phi;
    inertia_and_bias(m, th, w, &M, &Phi);
    return (tau - Phi) / M;
}

static double dphi_dw(const Model *m, double th, double w) {
    double dMp = -m->rho * m->A1 * sin(m->rho * th);
    return m->n * dMp * w + m->Bm;
}

static double tendon_tension(const Model *m, double th, double w, double tau) {
    double acc = acceleration(m, th, w, tau);
    return (tau - (m->Jm * acc + m->Bm * w)) / m->ra;
}

/* ---- ETDRK4 held-voltage step (Python: HeldVoltageIntegrator) --------------------------- */

#define SERIES_RADIUS 0.1
#define SERIES_TERMS 10
#define MAX_SUBSTEP 5e-3
#define NF 12

/* phi1..phi4 of z (phi_k(z) = sum_j z^j/(j+k)!): Taylor series below |z| = 0.1, closed
 * form above; one version for real and one for complex eigenvalues, as in Python. */
#define PHI(NAME, T, EXP, ABS)                                                   \
    static void NAME(T z, T p[4]) {                                              \
        if (ABS(z) < SERIES_RADIUS) {                                            \
            T term = 1.0;                                                        \
            p[0] = p[1] = p[2] = p[3] = 0.0;                                     \
            for (int j = 0; j < SERIES_TERMS; j++) {                             \
                double d1 = j + 1.0, d2 = d1 * (j + 2), d3 = d2 * (j + 3);       \
                p[0] += term / d1;                                               \
                p[1] += term / d2;                                               \
                p[2] += term / d3;                                               \
                p[3] += term / (d3 * (j + 4));                                   \
                term *= z / d1;                                                  \
            }                                                                    \
            return;                                                              \
        }                                                                        \
        T ez = EXP(z);                                                           \
        p[0] = (ez - 1.0) / z;                                                   \
        p[1] = (p[0] - 1.0) / z;                                                 \
        p[2] = (p[1] - 0.5) / z;                                                 \
        p[3] = (p[2] - 1.0 / 6.0) / z;                                           \
    }
PHI(phi_real, double, exp, fabs)
PHI(phi_cplx, cplx, cexp, cabs)

#define WEIGHTS(T, EXP, PHI)                                                     \
    static void weights_##T(T z, double h, T w[NF]) {                            \
        T p[4], q[4];                                                            \
        PHI(z, p);                                                               \
        PHI(0.5 * z, q);                                                         \
        w[0] = EXP(z);                                                           \
        w[1] = EXP(0.5 * z);                                                     \
        w[2] = 0.5 * h * q[0];                                                   \
        w[3] = h * (p[0] - 3.0 * p[1] + 4.0 * p[2]);                             \
        w[4] = 2.0 * h * (p[1] - 2.0 * p[2]);                                    \
        w[5] = h * (4.0 * p[2] - p[1]);                                          \
        w[6] = h * p[0];                                                         \
        w[7] = 0.5 * h * q[0];                                                   \
        w[8] = 0.25 * h * h * q[1];                                              \
        w[9] = h * h * (p[1] - 3.0 * p[2] + 4.0 * p[3]);                         \
        w[10] = 2.0 * h * h * (p[2] - 2.0 * p[3]);                               \
        w[11] = h * h * (4.0 * p[3] - p[2]);                                     \
    }
WEIGHTS(double, exp, phi_real)
WEIGHTS(cplx, cexp, phi_cplx)

/* The twelve ETDRK4 functions of the 2x2 block J, each (m11, m12, m21, m22), by
 * Sylvester's formula; a (near) double eigenvalue is split symmetrically. */
static void matrix_functions(double J11, double J12, double J21, double J22, double h,
                             double out[NF][4]) {
    double tr = J11 + J22, det = J11 * J22 - J12 * J21;
    double disc = 0.25 * tr * tr - det, mean = 0.5 * tr;
    double scale = fabs(mean) > 1.0 ? fabs(mean) : 1.0;
    int real = disc >= 0.0;
    double rroot = real ? sqrt(disc) : 0.0;
    cplx croot = real ? 0.0 : csqrt((cplx)disc);
    double mag = real ? fabs(rroot) : cabs(croot);
    if (mag < 1e-6 * scale) {
        real = 1;
        rroot = 1e-6 * scale;
    }
    if (real) {
        double l1 = mean + rroot, l2 = mean - rroot, d = l1 - l2, w1[NF], w2[NF];
        weights_double(h * l1, h, w1);
        weights_double(h * l2, h, w2);
        for (int k = 0; k < NF; k++) {
            double alpha = (w1[k] - w2[k]) / d, beta = (w2[k] * l1 - w1[k] * l2) / d;
            out[k][0] = alpha * J11 + beta;
            out[k][1] = alpha * J12;
            out[k][2] = alpha * J21;
            out[k][3] = alpha * J22 + beta;
        }
    } else {
        cplx l1 = mean + croot, l2 = mean - croot, d = l1 - l2, w1[NF], w2[NF];
        weights_cplx(h * l1, h, w1);
        weights_cplx(h * l2, h, w2);
        for (int k = 0; k < NF; k++) {
            cplx alpha = (w1[k] - w2[k]) / d, beta = (w2[k] * l1 - w1[k] * l2) / d;
            out[k][0] = creal(alpha * J11 + beta);
            out[k][1] = creal(alpha * J12);
            out[k][2] = creal(alpha * J21);
            out[k][3] = creal(alpha * J22 + beta);
        }
    }
}

static void held_voltage_step(const Model *m, double x[3], double E, double h) {
    int nsub = (int)ceil(h / MAX_SUBSTEP - 1e-9);
    if (nsub < 1) nsub = 1;
    double hs = h / nsub, th = x[0], w = x[1], tau = x[2], M, Phi, F[NF][4];
    inertia_and_bias(m, th, w, &M, &Phi);
    double J11 = -dphi_dw(m, th, w) / M, J12 = 1.0 / M, J21 = -m->b, J22 = -m->a;
    matrix_functions(J11, J12, J21, J22, hs, F);
    const double *Em = F[0], *Hm = F[1], *Q = F[2], *A = F[3], *B = F[4], *C = F[5];
    const double *gE = F[6], *gH = F[7], *gQ = F[8], *gA = F[9], *gB = F[10], *gC = F[11];
    double Nt = m->c * E;
    double qt1 = Q[1] * Nt, qt2 = Q[3] * Nt, gqt = gQ[1] * Nt;
    double ft1 = (A[1] + 2.0 * B[1] + C[1]) * Nt, ft2 = (A[3] + 2.0 * B[3] + C[3]) * Nt;
    double gft = (gA[1] + 2.0 * gB[1] + gC[1]) * Nt;
    for (int i = 0; i < nsub; i++) {
        double Hw = Hm[0] * w + Hm[1] * tau, Ht = Hm[2] * w + Hm[3] * tau;
        double Hth = th + gH[0] * w + gH[1] * tau;
        double N1 = acceleration(m, th, w, tau) - J11 * w - J12 * tau;
        double w_a = Hw + Q[0] * N1 + qt1, t_a = Ht + Q[2] * N1 + qt2;
        double th_a = Hth + gQ[0] * N1 + gqt;
        double N2 = acceleration(m, th_a, w_a, t_a) - J11 * w_a - J12 * t_a;
        double w_b = Hw + Q[0] * N2 + qt1, t_b = Ht + Q[2] * N2 + qt2;
        double th_b = Hth + gQ[0] * N2 + gqt;
        double N3 = acceleration(m, th_b, w_b, t_b) - J11 * w_b - J12 * t_b;
        double Nc = 2.0 * N3 - N1;
        double w_c = Hm[0] * w_a + Hm[1] * t_a + Q[0] * Nc + qt1;
        double t_c = Hm[2] * w_a + Hm[3] * t_a + Q[2] * Nc + qt2;
        double th_c = th_a + gH[0] * w_a + gH[1] * t_a + gQ[0] * Nc + gqt;
        double N4 = acceleration(m, th_c, w_c, t_c) - J11 * w_c - J12 * t_c;
        double N23 = N2 + N3;
        double th_n = th + gE[0] * w + gE[1] * tau + gA[0] * N1 + gB[0] * N23 + gC[0] * N4 + gft;
        double w_n = Em[0] * w + Em[1] * tau + A[0] * N1 + B[0] * N23 + C[0] * N4 + ft1;
        double t_n = Em[2] * w + Em[3] * tau + A[2] * N1 + B[2] * N23 + C[2] * N4 + ft2;
        th = th_n;
        w = w_n;
        tau = t_n;
    }
    x[0] = th;
    x[1] = w;
    x[2] = tau;
}

/* ---- FMI 2.0 co-simulation interface ------------------------------------------------- */

typedef struct {
    double r[N_VARS]; /* Real variables by value reference */
    int b[N_VARS];    /* Boolean variables by value reference */
    double x[3];      /* theta1, omega1, tau_a */
    double time;
    int initialized, slack;
    Model model;
    char *name;
    fmi2CallbackFunctions cb;
} Plant;

static void logmsg(Plant *p, fmi2Status s, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, s, category, "%s", buf);
}

static void reset_values(Plant *p) {
    for (int i = 0; i < N_VARS; i++) {
        p->r[i] = REAL_START[i];
        p->b[i] = BOOL_START[i];
    }
    p->time = 0.0;
    p->initialized = 0;
    p->slack = 0;
}

/* First invalid parameter as a message, or NULL (FingerParameters.validate and the
 * plant's start checks in fmu_src). */
static int check_parameters(Plant *p, char *msg, size_t len) {
    for (int i = 0; i < N_PLANT_PARAMS; i++) {
        int vr = PLANT_PARAM_VR[i];
        double v = p->r[vr];
        const char *name = VAR_NAME[vr];
        if (!isfinite(v)) {
            snprintf(msg, len, "parameter %s = %.17g is not finite", name, v);
            return 1;
        }
        if (vr == VR_g) continue;
        int nonneg = vr == VR_k_s1 || vr == VR_k_s2 || vr == VR_B || vr == VR_m_slider;
        if (nonneg ? v < 0.0 : v <= 0.0) {
            snprintf(msg, len, "parameter %s = %.17g must be %s 0", name, v, nonneg ? ">=" : ">");
            return 1;
        }
    }
    double th0 = p->r[VR_theta1_start], w0 = p->r[VR_omega1_start], lim = p->r[VR_theta1_limit];
    if (!isfinite(th0)) {
        snprintf(msg, len, "parameter theta1_start = %.17g is not finite", th0);
        return 1;
    }
    if (!isfinite(w0)) {
        snprintf(msg, len, "parameter omega1_start = %.17g is not finite", w0);
        return 1;
    }
    if (!(lim > 0.0)) {
        snprintf(msg, len, "parameter theta1_limit = %.17g must be > 0", lim);
        return 1;
    }
    if (fabs(th0) > lim) {
        snprintf(msg, len, "parameter theta1_start = %.17g rad is beyond theta1_limit = %.17g rad",
                 th0, lim);
        return 1;
    }
    return 0;
}

static void start_state(const Plant *p, const Model *m, double x[3]) {
    double M, Phi, th0 = p->r[VR_theta1_start];
    inertia_and_bias(m, th0, 0.0, &M, &Phi);
    x[0] = th0;
    x[1] = p->r[VR_omega1_start];
    x[2] = p->b[VR_start_at_equilibrium] ? Phi : 0.0;
}

static double output(Plant *p, int vr) {
    Model m;
    double x[3];
    const Model *mp = &p->model;
    if (!p->initialized) {
        char msg[256];
        if (check_parameters(p, msg, sizeof msg)) return NAN;
        model_init(&m, p->r);
        start_state(p, &m, x);
        mp = &m;
    } else {
        memcpy(x, p->x, sizeof x);
    }
    switch (vr) {
    case VR_theta1: return x[0];
    case VR_omega1: return x[1];
    case VR_tau_a: return x[2];
    case VR_theta2: return (mp->r1 / mp->r2) * x[0];
    case VR_current: return x[2] / mp->Kt;
    case VR_tendon_tension: return tendon_tension(mp, x[0], x[1], x[2]);
    case VR_slider_x: return mp->r1 * x[0];
    default: return p->r[vr];
    }
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)resources; (void)visible; (void)loggingOn;
    if (!cb || !name) return NULL;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, MODEL_GUID) != 0) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                       "%s", type != fmi2CoSimulation ? "only co-simulation is supported"
                                                      : "GUID does not match the modelDescription");
        return NULL;
    }
    Plant *p = calloc(1, sizeof(Plant));
    if (!p) return NULL;
    p->name = malloc(strlen(name) + 1);
    if (!p->name) {
        free(p);
        return NULL;
    }
    strcpy(p->name, name);
    p->cb = *cb;
    reset_values(p);
    return p;
}

void fmi2FreeInstance(fmi2Component c) {
    Plant *p = c;
    if (!p) return;
    free(p->name);
    free(p);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Plant *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Plant *p = c;
    char msg[256];
    if (check_parameters(p, msg, sizeof msg)) {
        logmsg(p, fmi2Error, "logStatusError", "%s: %s", p->name, msg);
        return fmi2Error;
    }
    model_init(&p->model, p->r);
    start_state(p, &p->model, p->x);
    p->initialized = 1;
    double T = tendon_tension(&p->model, p->x[0], p->x[1], p->x[2]);
    p->slack = T < 0.0;
    if (p->slack)
        logmsg(p, fmi2Warning, "logStatusWarning",
               "tendon tension %.6g N < 0 at the start t = %.6g s: the taut-tendon assumption "
               "of the model is violated", T, p->time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    reset_values((Plant *)c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || VAR_TYPE[vr[i]] != 'R') {
            logmsg(p, fmi2Error, "logStatusError", "fmi2GetReal: no Real with valueReference %u",
                   (unsigned)vr[i]);
            return fmi2Error;
        }
        v[i] = output(p, (int)vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || VAR_TYPE[vr[i]] != 'B') {
            logmsg(p, fmi2Error, "logStatusError",
                   "fmi2GetBoolean: no Boolean with valueReference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        v[i] = p->b[vr[i]] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    (void)vr; (void)v;
    if (n == 0) return fmi2OK;
    logmsg(c, fmi2Error, "logStatusError", "fmi2GetInteger: the plant has no Integer");
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    (void)vr; (void)v;
    if (n == 0) return fmi2OK;
    logmsg(c, fmi2Error, "logStatusError", "fmi2GetString: the plant has no String");
    return fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || VAR_TYPE[vr[i]] != 'R' || VAR_CAUSALITY[vr[i]] == 'o') {
            logmsg(p, fmi2Error, "logStatusError",
                   "fmi2SetReal: valueReference %u is not a settable Real", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (p->initialized && VAR_CAUSALITY[vr[i]] == 'p') {
            logmsg(p, fmi2Error, "logStatusError",
                   "fmi2SetReal: parameter %s is fixed after initialization", VAR_NAME[vr[i]]);
            return fmi2Error;
        }
        p->r[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || VAR_TYPE[vr[i]] != 'B' || p->initialized) {
            logmsg(p, fmi2Error, "logStatusError",
                   "fmi2SetBoolean: valueReference %u is not a settable Boolean now",
                   (unsigned)vr[i]);
            return fmi2Error;
        }
        p->b[vr[i]] = v[i] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    (void)vr; (void)v;
    if (n == 0) return fmi2OK;
    logmsg(c, fmi2Error, "logStatusError", "fmi2SetInteger: the plant has no Integer");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    (void)vr; (void)v;
    if (n == 0) return fmi2OK;
    logmsg(c, fmi2Error, "logStatusError", "fmi2SetString: the plant has no String");
    return fmi2Error;
}

static fmi2Status unsupported(fmi2Component c, const char *what) {
    logmsg(c, fmi2Error, "logStatusError", "%s is not supported", what);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)b; (void)n; (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)vr; (void)n; (void)o; (void)v;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)vr; (void)n; (void)o; (void)v;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    Plant *p = c;
    (void)noPrior;
    if (!p->initialized) {
        logmsg(p, fmi2Error, "logStatusError", "%s: fmi2DoStep before initialization", p->name);
        return fmi2Error;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        logmsg(p, fmi2Error, "logStatusError", "%s: communicationStepSize = %.17g must be > 0",
               p->name, h);
        return fmi2Error;
    }
    if (fabs(t - p->time) > 1e-9 * fmax(fabs(t), fabs(p->time)) && fabs(t - p->time) > 1e-9 * h) {
        logmsg(p, fmi2Error, "logStatusError",
               "%s: currentCommunicationPoint = %.17g but the FMU is at t = %.17g", p->name, t,
               p->time);
        return fmi2Error;
    }
    double E = p->r[VR_E];
    if (!isfinite(E)) {
        logmsg(p, fmi2Error, "logStatusError", "%s: input E = %.17g V at t = %.17g", p->name, E, t);
        return fmi2Error;
    }
    double x[3] = {p->x[0], p->x[1], p->x[2]};
    held_voltage_step(&p->model, x, E, h);
    double t_end = t + h, lim = p->r[VR_theta1_limit];
    if (!isfinite(x[0]) || !isfinite(x[1]) || !isfinite(x[2]) || fabs(x[0]) > lim) {
        logmsg(p, fmi2Discard, "logStatusDiscard",
               "plant diverged in the step to t = %.6g s: theta1 = %.17g rad, omega1 = %.17g "
               "rad/s, tau_a = %.17g N.m (|theta1| bound theta1_limit = %.17g rad, E = %.17g V)",
               t_end, x[0], x[1], x[2], lim, E);
        return fmi2Discard;
    }
    memcpy(p->x, x, sizeof x);
    p->time = t_end;
    double T = tendon_tension(&p->model, x[0], x[1], x[2]);
    if (T < 0.0 && !p->slack)
        logmsg(p, fmi2Warning, "logStatusWarning",
               "tendon tension %.6g N < 0 at t = %.6g s: the taut-tendon assumption of the model "
               "is violated", T, t_end);
    p->slack = T < 0.0;
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; (void)v;
    return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) {
        *v = ((Plant *)c)->time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus for this kind");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k; (void)v;
    return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)k; (void)v;
    return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k; (void)v;
    return unsupported(c, "fmi2GetStringStatus");
}
