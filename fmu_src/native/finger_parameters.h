/* The plant parameters of a native FMU's variables (plant and controller alike: the
 * controller carries its own copy of them under the same names, config.h gives the
 * value references). */
#ifndef FINGER_PARAMETERS_H
#define FINGER_PARAMETERS_H
#include "visibility.h"
#include "finger_model.h"
INTERNAL_BEGIN

static FingerParameters finger_parameters(const double *r) {
    FingerParameters p;
    p.m1 = r[VR_m1];
    p.m2 = r[VR_m2];
    p.l1 = r[VR_l1];
    p.l2 = r[VR_l2];
    p.r1 = r[VR_r1];
    p.r2 = r[VR_r2];
    p.ra = r[VR_ra];
    p.J = r[VR_J];
    p.B = r[VR_B];
    p.m_slider = r[VR_m_slider];
    p.k_s1 = r[VR_k_s1];
    p.k_s2 = r[VR_k_s2];
    p.g = r[VR_g];
    p.L = r[VR_L];
    p.Ra = r[VR_Ra];
    p.Kt = r[VR_Kt];
    p.Kb = r[VR_Kb];
    return p;
}
INTERNAL_END
#endif
