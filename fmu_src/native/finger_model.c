/* The reduced finger model and its held-voltage integrator: see finger_model.h. It mirrors
 * fmu_src/model.py operation for operation (keep them in step): every expression follows
 * it term by term and in the same order (x**2 is pow, as in CPython), so that results
 * agree to the bit. */
#include "finger_model.h"

#include <float.h>
#include <math.h>

/* ---- complex numbers, with CPython's formulas (Objects/complexobject.c, cmathmodule.c) -- */

typedef struct {
    double re, im;
} Cplx;

static Cplx cx(double re, double im) {
    Cplx z;
    z.re = re;
    z.im = im;
    return z;
}
static Cplx c_add(Cplx a, Cplx b) { return cx(a.re + b.re, a.im + b.im); }
static Cplx c_sub(Cplx a, Cplx b) { return cx(a.re - b.re, a.im - b.im); }
static Cplx c_mul(Cplx a, Cplx b) { return cx(a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re); }
/* a float times a complex: CPython makes the float complex(f, 0.0) */
static Cplx c_scale(double f, Cplx b) { return c_mul(cx(f, 0.0), b); }
static Cplx c_div(Cplx a, Cplx b) {
    double abs_re = b.re < 0 ? -b.re : b.re, abs_im = b.im < 0 ? -b.im : b.im;
    if (abs_re >= abs_im) {
        if (abs_re == 0.0) return cx(0.0, 0.0); /* CPython raises ZeroDivisionError */
        double ratio = b.im / b.re, denom = b.re + b.im * ratio;
        return cx((a.re + a.im * ratio) / denom, (a.im - a.re * ratio) / denom);
    }
    if (abs_im >= abs_re) {
        double ratio = b.re / b.im, denom = b.re * ratio + b.im;
        return cx((a.re * ratio + a.im) / denom, (a.im * ratio - a.re) / denom);
    }
    return cx(NAN, NAN);
}
/* complex / float and complex - float: CPython makes the float complex(f, 0.0) */
static Cplx c_divf(Cplx a, double f) { return c_div(a, cx(f, 0.0)); }
static Cplx c_subf(Cplx a, double f) { return c_sub(a, cx(f, 0.0)); }
static double c_abs(Cplx z) { return hypot(z.re, z.im); }
static Cplx c_exp(Cplx z) {
    double l;
    if (z.re > 708.0) { /* CM_LOG_LARGE_DOUBLE, as cmath.exp */
        l = exp(z.re - 1.0);
        return cx(l * cos(z.im) * 2.718281828459045, l * sin(z.im) * 2.718281828459045);
    }
    l = exp(z.re);
    return cx(l * cos(z.im), l * sin(z.im));
}
/* cmath.sqrt of a negative real d */
static Cplx c_sqrt_negative(double d) {
    double ax = fabs(d) / 8.0;
    double s = 2.0 * sqrt(ax + hypot(ax, 0.0 / 8.0));
    return cx(0.0 / (2.0 * s), s);
}

/* ---- the reduced model (Python: ReducedModel) -------------------------------------------- */

void reduced_model_init(ReducedModel *m, const FingerParameters *p) {
    double rho = p->r1 / p->r2;                  /* -, theta2/theta1 (eq. 5) */
    double c1 = p->l1 / 2.0;                     /* m, centre of mass of link 1 */
    double c2 = p->l2 / 2.0;                     /* m, centre of mass of link 2 */
    double I1 = p->m1 * pow(p->l1, 2.0) / 12.0;  /* kg.m^2 */
    double I2 = p->m2 * pow(p->l2, 2.0) / 12.0;  /* kg.m^2 */
    m->p = *p;
    m->rho = rho;
    m->n = p->ra / p->r1;
    /* Reduced finger inertia M' = M11 + 2*rho*M12 + rho^2*M22 */
    m->A0 = p->m1 * pow(c1, 2.0) + I1 + p->m2 * (pow(p->l1, 2.0) + pow(c2, 2.0)) + I2
            + 2.0 * rho * (p->m2 * pow(c2, 2.0) + I2)
            + pow(rho, 2.0) * (p->m2 * pow(c2, 2.0) + I2);
    m->A1 = 2.0 * p->m2 * p->l1 * c2 * (1.0 + rho);          /* kg.m^2, cos(theta2) part */
    m->ga = (p->m1 * c1 + p->m2 * p->l1) * p->g;             /* N.m, cos(theta1) part */
    m->gb = (1.0 + rho) * p->m2 * c2 * p->g;                 /* N.m, cos(theta1 + theta2) */
    m->ks = p->k_s1 + pow(rho, 2.0) * p->k_s2;               /* N.m/rad */
    m->Jm = (p->J + p->m_slider * pow(p->ra, 2.0)) / m->n;   /* kg.m^2, rotor + slider */
    m->Bm = p->B / m->n;                                     /* N.m.s/rad */
    m->a = p->Ra / p->L;                                     /* 1/s */
    m->b = p->Kt * p->Kb * (p->r1 / p->ra) / p->L;           /* N.m/rad, back-EMF term */
    m->c = p->Kt / p->L;                                     /* N.m/(V.s) */
}

void inertia_and_bias(const ReducedModel *m, double th, double w, double *M, double *Phi) {
    double rho = m->rho, n = m->n;
    double Mp = m->A0 + m->A1 * cos(rho * th);                      /* kg.m^2, M' */
    double Cw = -0.5 * rho * m->A1 * sin(rho * th) * w * w;         /* N.m, C'(th, w)*w */
    double Gp = m->ga * cos(th) + m->gb * cos((1.0 + rho) * th);    /* N.m, G' */
    double Kp = m->ks * th;                                         /* N.m, K' */
    *M = n * Mp + m->Jm;                                            /* kg.m^2, M'' */
    *Phi = n * (Cw + Gp + Kp) + m->Bm * w;                          /* N.m, C''w + G'' + K'' */
}

void model_terms(const ReducedModel *m, double th, double w, double out[5]) {
    double M, Phi, rho = m->rho, n = m->n;
    inertia_and_bias(m, th, w, &M, &Phi);
    double dMp = -rho * m->A1 * sin(rho * th);                      /* kg.m^2/rad */
    double ddMp = -rho * rho * m->A1 * cos(rho * th);               /* kg.m^2/rad^2 */
    double dGp = (-m->ga * sin(th) - (1.0 + rho) * m->gb * sin((1.0 + rho) * th));
    out[0] = M;
    out[1] = n * dMp;
    out[2] = Phi;
    out[3] = n * (0.5 * ddMp * w * w + dGp + m->ks);                /* N.m/rad */
    out[4] = n * dMp * w + m->Bm;                                   /* N.m.s/rad */
}

double acceleration(const ReducedModel *m, double th, double w, double tau) {
    double M, Phi;
    inertia_and_bias(m, th, w, &M, &Phi);
    return (tau - Phi) / M;
}

double tendon_tension(const ReducedModel *m, double th, double w, double tau) {
    double acc = acceleration(m, th, w, tau);          /* rad/s^2 */
    double motor_side = m->Jm * acc + m->Bm * w;       /* N.m at the motor shaft */
    return (tau - motor_side) / m->p.ra;
}

double equilibrium_torque(const ReducedModel *m, double th) {
    double t[5];
    model_terms(m, th, 0.0, t);
    return t[2];
}

double torque_rate(const ReducedModel *m, double w, double tau, double E) {
    return -m->a * tau - m->b * w + m->c * E;
}

double voltage_for_torque(const ReducedModel *m, double tau, double w) {
    return (m->p.Ra / m->p.Kt) * tau + m->p.Kb * (m->p.r1 / m->p.ra) * w;
}

/* ---- ETDRK4 held-voltage step (Python: HeldVoltageIntegrator) ----------------------------- */

#define SERIES_RADIUS 0.1
#define SERIES_TERMS 10
#define NF 12

/* e^z and phi1..phi4 of a real z */
static void phi_real(double z, double p[5]) {
    p[0] = exp(z);
    if (fabs(z) < SERIES_RADIUS) {
        double term = 1.0;
        p[1] = p[2] = p[3] = p[4] = 0.0;
        for (int j = 0; j < SERIES_TERMS; j++) {
            double d1 = j + 1.0, d2 = d1 * (j + 2), d3 = d2 * (j + 3);
            p[1] += term / d1;
            p[2] += term / d2;
            p[3] += term / d3;
            p[4] += term / (d3 * (j + 4));
            term *= z / d1;
        }
        return;
    }
    p[1] = (p[0] - 1.0) / z;
    p[2] = (p[1] - 1.0) / z;
    p[3] = (p[2] - 0.5) / z;
    p[4] = (p[3] - 1.0 / 6.0) / z;
}

static void phi_cplx(Cplx z, Cplx p[5]) {
    p[0] = c_exp(z);
    if (c_abs(z) < SERIES_RADIUS) {
        Cplx term = cx(1.0, 0.0);
        p[1] = p[2] = p[3] = p[4] = cx(0.0, 0.0);
        for (int j = 0; j < SERIES_TERMS; j++) {
            double d1 = j + 1.0, d2 = d1 * (j + 2), d3 = d2 * (j + 3);
            p[1] = c_add(p[1], c_divf(term, d1));
            p[2] = c_add(p[2], c_divf(term, d2));
            p[3] = c_add(p[3], c_divf(term, d3));
            p[4] = c_add(p[4], c_divf(term, d3 * (j + 4)));
            term = c_mul(term, c_divf(z, d1));
        }
        return;
    }
    p[1] = c_div(c_subf(p[0], 1.0), z);
    p[2] = c_div(c_subf(p[1], 1.0), z);
    p[3] = c_div(c_subf(p[2], 0.5), z);
    p[4] = c_div(c_subf(p[3], 1.0 / 6.0), z);
}

static void weights_real(double z, double h, double w[NF]) {
    double p[5], q[5];
    phi_real(z, p);
    phi_real(0.5 * z, q);
    w[0] = p[0];
    w[1] = q[0];
    w[2] = 0.5 * h * q[1];
    w[3] = h * (p[1] - 3.0 * p[2] + 4.0 * p[3]);
    w[4] = 2.0 * h * (p[2] - 2.0 * p[3]);
    w[5] = h * (4.0 * p[3] - p[2]);
    w[6] = h * p[1];
    w[7] = 0.5 * h * q[1];
    w[8] = 0.25 * h * h * q[2];
    w[9] = h * h * (p[2] - 3.0 * p[3] + 4.0 * p[4]);
    w[10] = 2.0 * h * h * (p[3] - 2.0 * p[4]);
    w[11] = h * h * (4.0 * p[4] - p[3]);
}

static void weights_cplx(Cplx z, double h, Cplx w[NF]) {
    Cplx p[5], q[5];
    phi_cplx(z, p);
    phi_cplx(c_scale(0.5, z), q);
    w[0] = p[0];
    w[1] = q[0];
    w[2] = c_scale(0.5 * h, q[1]);
    w[3] = c_scale(h, c_add(c_sub(p[1], c_scale(3.0, p[2])), c_scale(4.0, p[3])));
    w[4] = c_scale(2.0 * h, c_sub(p[2], c_scale(2.0, p[3])));
    w[5] = c_scale(h, c_sub(c_scale(4.0, p[3]), p[2]));
    w[6] = c_scale(h, p[1]);
    w[7] = c_scale(0.5 * h, q[1]);
    w[8] = c_scale(0.25 * h * h, q[2]);
    w[9] = c_scale(h * h, c_add(c_sub(p[2], c_scale(3.0, p[3])), c_scale(4.0, p[4])));
    w[10] = c_scale(2.0 * h * h, c_sub(p[3], c_scale(2.0, p[4])));
    w[11] = c_scale(h * h, c_sub(c_scale(4.0, p[4]), p[3]));
}

/* The twelve ETDRK4 functions of the 2x2 block J, each (m11, m12, m21, m22), by
 * Sylvester's formula; a (near) double eigenvalue is split symmetrically. */
static void matrix_functions(double J11, double J12, double J21, double J22, double h,
                             double out[NF][4]) {
    double tr = J11 + J22, det = J11 * J22 - J12 * J21;
    double disc = 0.25 * tr * tr - det;
    int real = disc >= 0.0;
    double mean = 0.5 * tr, scale = fabs(mean) > 1.0 ? fabs(mean) : 1.0;
    double rroot = 0.0;
    Cplx croot = cx(0.0, 0.0);
    if (real) rroot = sqrt(disc);
    else croot = c_sqrt_negative(disc);
    if ((real ? fabs(rroot) : c_abs(croot)) < 1e-6 * scale) {
        /* Python: root becomes the real 1e-6*scale (the complex path then carries zero
         * imaginary parts, the same numbers) */
        real = 1;
        rroot = 1e-6 * scale;
    }
    if (real) {
        double l1 = mean + rroot, l2 = mean - rroot, d = l1 - l2, w1[NF], w2[NF];
        weights_real(h * l1, h, w1);
        weights_real(h * l2, h, w2);
        for (int k = 0; k < NF; k++) {
            double alpha = (w1[k] - w2[k]) / d, beta = (w2[k] * l1 - w1[k] * l2) / d;
            out[k][0] = alpha * J11 + beta;
            out[k][1] = alpha * J12;
            out[k][2] = alpha * J21;
            out[k][3] = alpha * J22 + beta;
        }
        return;
    }
    Cplx l1 = c_add(cx(mean, 0.0), croot), l2 = c_sub(cx(mean, 0.0), croot), d = c_sub(l1, l2);
    Cplx w1[NF], w2[NF];
    weights_cplx(c_mul(cx(h, 0.0), l1), h, w1);
    weights_cplx(c_mul(cx(h, 0.0), l2), h, w2);
    for (int k = 0; k < NF; k++) {
        Cplx alpha = c_div(c_sub(w1[k], w2[k]), d);
        Cplx beta = c_div(c_sub(c_mul(w2[k], l1), c_mul(w1[k], l2)), d);
        out[k][0] = c_add(c_scale(J11, alpha), beta).re;
        out[k][1] = c_scale(J12, alpha).re;
        out[k][2] = c_scale(J21, alpha).re;
        out[k][3] = c_add(c_scale(J22, alpha), beta).re;
    }
}

void integrator_init(HeldVoltageIntegrator *it, const ReducedModel *m, double max_substep) {
    it->model = m;
    it->max_substep = max_substep;
    it->have_last = 0;
}

long integrator_substeps(const HeldVoltageIntegrator *it, double h) {
    double n = ceil(h / it->max_substep - 1e-9);
    if (!(n >= 1.0)) return 1;
    return n > 2e9 ? 2000000000L : (long)n;
}

static void linear_part(HeldVoltageIntegrator *it, const double x[3], double h) {
    if (it->have_last && x[0] == it->last_th && x[1] == it->last_w && h == it->last_h) return;
    const ReducedModel *m = it->model;
    double t[5];
    it->nsub = (int)integrator_substeps(it, h);
    it->hs = h / it->nsub;
    model_terms(m, x[0], x[1], t);
    /* Linear part: (w, tau)' = [[J11, J12], [J21, J22]] (w, tau) + (Nw, Nt), th' = w */
    it->J11 = -t[4] / t[0];
    it->J12 = 1.0 / t[0];
    it->M0 = t[0];
    it->Phi0 = t[2];
    matrix_functions(it->J11, it->J12, -m->b, -m->a, it->hs, it->F);
    it->have_last = 1;
    it->last_th = x[0];
    it->last_w = x[1];
    it->last_h = h;
}

int integrator_voltage_gain(HeldVoltageIntegrator *it, const double x[3], double h, double out[2]) {
    linear_part(it, x, h);
    if (it->nsub != 1) return 0;
    double c = it->model->c;
    const double (*f)[4] = (const double (*)[4])it->F;
    out[0] = c * (f[9][1] + 2.0 * f[10][1] + f[11][1]);
    out[1] = c * (f[3][1] + 2.0 * f[4][1] + f[5][1]);
    return 1;
}

void integrator_step(HeldVoltageIntegrator *it, double x[3], double E, double h) {
    const ReducedModel *m = it->model;
    linear_part(it, x, h);
    const double (*F)[4] = (const double (*)[4])it->F;
    const double *Em = F[0], *Hm = F[1], *Q = F[2], *A = F[3], *B = F[4], *C = F[5];
    const double *gE = F[6], *gH = F[7], *gQ = F[8], *gA = F[9], *gB = F[10], *gC = F[11];
    double th = x[0], w = x[1], tau = x[2], J11 = it->J11, J12 = it->J12;
    double Nt = m->c * E; /* N.m/s, remainder of the torque equation */
    double qt1 = Q[1] * Nt, qt2 = Q[3] * Nt, gqt = gQ[1] * Nt;
    double ft1 = (A[1] + 2.0 * B[1] + C[1]) * Nt, ft2 = (A[3] + 2.0 * B[3] + C[3]) * Nt;
    double gft = (gA[1] + 2.0 * gB[1] + gC[1]) * Nt;
    double acc_start = (tau - it->Phi0) / it->M0;
    for (int k = 0; k < it->nsub; k++) {
        double Hw = Hm[0] * w + Hm[1] * tau, Ht = Hm[2] * w + Hm[3] * tau;
        double Hth = th + gH[0] * w + gH[1] * tau;
        /* stage a */
        double N1 = (k == 0 ? acc_start : acceleration(m, th, w, tau)) - J11 * w - J12 * tau;
        double w_a = Hw + Q[0] * N1 + qt1, t_a = Ht + Q[2] * N1 + qt2;
        double th_a = Hth + gQ[0] * N1 + gqt;
        /* stage b */
        double N2 = acceleration(m, th_a, w_a, t_a) - J11 * w_a - J12 * t_a;
        double w_b = Hw + Q[0] * N2 + qt1, t_b = Ht + Q[2] * N2 + qt2;
        double th_b = Hth + gQ[0] * N2 + gqt;
        /* stage c */
        double N3 = acceleration(m, th_b, w_b, t_b) - J11 * w_b - J12 * t_b;
        double Nc = 2.0 * N3 - N1;
        double w_c = Hm[0] * w_a + Hm[1] * t_a + Q[0] * Nc + qt1;
        double t_c = Hm[2] * w_a + Hm[3] * t_a + Q[2] * Nc + qt2;
        double th_c = th_a + gH[0] * w_a + gH[1] * t_a + gQ[0] * Nc + gqt;
        /* new state */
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

/* ---- partial derivatives of the state equations and the outputs ---------------------------
 * Differentiated by hand from the equations above (docs/model.md, "Partial derivatives"):
 *   omega1' = (tau - Phi(th, w)) / M(th)
 *     d/dth = -(dPhi/dth + omega1' * dM/dth) / M,  d/dw = -(dPhi/dw) / M,  d/dtau = 1/M
 *   tau'    = -a*tau - b*w + c*E
 *   T       = (tau - Jm*omega1' - Bm*w) / ra   (the tendon tension)
 * No output depends on E (no direct feedthrough); only tau' does. */
void finger_jacobian(const ReducedModel *m, const double x[3], FingerJacobian *jac) {
    double t[5];
    model_terms(m, x[0], x[1], t);
    double M = t[0], dM = t[1], Phi = t[2], dPhi_th = t[3], dPhi_w = t[4];
    double acc = (x[2] - Phi) / M;                      /* rad/s^2, omega1' */
    double dacc_th = -(dPhi_th + acc * dM) / M;         /* 1/s^2 */
    double dacc_w = -dPhi_w / M;                        /* 1/s */
    double dacc_tau = 1.0 / M;                          /* 1/(kg.m^2) */
    double ra = m->p.ra;
    int i, j;
    for (i = 0; i < 3; i++) {
        jac->dfdu[i] = 0.0;
        for (j = 0; j < 3; j++) jac->dfdx[i][j] = 0.0;
    }
    for (i = 0; i < FINGER_OUTPUTS; i++) {
        jac->dgdu[i] = 0.0;
        for (j = 0; j < 3; j++) jac->dgdx[i][j] = 0.0;
    }
    /* theta1' = omega1 */
    jac->dfdx[0][1] = 1.0;
    /* omega1' */
    jac->dfdx[1][0] = dacc_th;
    jac->dfdx[1][1] = dacc_w;
    jac->dfdx[1][2] = dacc_tau;
    /* tau_a' (eq. 17) */
    jac->dfdx[2][1] = -m->b;                            /* N.m/rad */
    jac->dfdx[2][2] = -m->a;                            /* 1/s */
    jac->dfdu[2] = m->c;                                /* N.m/(V.s) */
    /* the outputs */
    jac->dgdx[0][0] = 1.0;                              /* theta1 */
    jac->dgdx[1][1] = 1.0;                              /* omega1 */
    jac->dgdx[2][2] = 1.0;                              /* tau_a */
    jac->dgdx[3][0] = m->p.r1 / m->p.r2;                /* theta2 = rho*theta1 */
    jac->dgdx[4][2] = 1.0 / m->p.Kt;                    /* current, A/(N.m) */
    jac->dgdx[5][0] = -m->Jm * dacc_th / ra;            /* tendon tension, N/rad */
    jac->dgdx[5][1] = -(m->Jm * dacc_w + m->Bm) / ra;   /* N.s/rad */
    jac->dgdx[5][2] = (1.0 - m->Jm * dacc_tau) / ra;    /* 1/m */
    jac->dgdx[6][0] = m->p.r1;                          /* slider_x, m/rad */
}
