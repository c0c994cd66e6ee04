"""The exponential integrator's matrix functions against scipy.linalg.expm.

The oracle does not share a line with fmu_src/model.py: phi_0..phi_k of a matrix Z are
the top block row of expm of the augmented matrix

    [[Z, I, 0, ..., 0],
     [0, 0, I, ..., 0],
     ...
     [0, 0, 0, ..., 0]]

(Saad 1992, Sidje's Expokit: phi_j(Z) = sum_i Z^i/(i+j)!, the chain of identities shifts
the series by one factorial per block), which scipy computes by scaling and squaring with
Pade approximants. The ETDRK4 weights are then those of Cox and Matthews (2002) in phi
form, evaluated on the 3x3 linear part L3 = [[0, 1, 0], [0, J11, J12], [0, J21, J22]]
of (theta1, omega1, tau_a): its lower 2x2 block is the function of the (omega1, tau_a)
block J, and its first row beyond the (0, 0) entry is the theta1 row that the model
builds from divided differences. No divided difference appears in the oracle.

Comparison: entry by entry, each error in units of that entry's rounding scale (the terms
of the weight's phi combination in absolute value), with the tolerances derived below.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from scipy.linalg import expm

from fmu_src import model
from fmu_src.model import _SERIES_RADIUS, _etd_weights, _matrix_functions, _phi

EPS = np.finfo(float).eps

# Tolerances, from the rounding analysis of each path. Errors are measured entry by entry
# in units of the entry's rounding scale (the combination's terms in absolute value, see
# etdrk4_weights), so a weight like 4*phi4 - phi3 = -z/120 + ..., whose terms cancel, is
# held to what its terms allow.
# - Away from a double eigenvalue: phi_k by the recurrence phi_k = (phi_{k-1} - 1/(k-1)!)/z
#   divides a rounding error of eps by |z| at each level, so just above the series radius
#   |z| = 0.1 phi_4 carries eps/|z|^4 = 1e4 eps = 2.2e-12 absolute, 5e-11 of phi_4 = 1/24
#   (measured: 1.3e-11 for the scalar phi's, 1.2e-10 in the worst matrix entry, where the
#   Sylvester combination adds its factor |l1|/|l1 - l2|). 1e-9 leaves a margin of 8 over the
#   worst measured error; a series cut after 4 terms (8e-7) or an O(z) slip is far above it.
RTOL = 1e-9
# - Near a double eigenvalue the model splits the pair to d = l1 - l2 = 2e-6*max(|mean|, 1)
#   1/s. The splitting itself errs by O((h*d)^2), below 1e-16 here, but the divided
#   differences cancel: alpha = (f1 - f2)/d errs by eps/(h*d) relative (f is a function of
#   z = h*l, so the difference quotient is over h*d) and beta = (f2*l1 - f1*l2)/d by
#   eps*|mean|/d. DOUBLE_BOUND is that first-order estimate; the phi sums and weight
#   combinations add a few roundings more (measured: up to 4.5 times the estimate, 7.2e-8 at
#   a double eigenvalue of -0.5 1/s, where h*d = 1e-8). We allow 20 times the estimate.
DOUBLE_SPLIT = 2e-6  # the model's relative split, l1 - l2 over max(|mean|, 1)
DOUBLE_MARGIN = 20.0


def double_bound(mean: float, h: float) -> float:
    """First-order rounding estimate of the matrix functions at a double eigenvalue `mean`."""
    d = DOUBLE_SPLIT * max(abs(mean), 1.0)
    return EPS * (1.0 / (h * d) + abs(mean) / d)


WEIGHT_NAMES = ("E", "H", "Q", "A", "B", "C")  # e^(hJ), e^(hJ/2), Q, F1, F2, F3 (Cox-Matthews)


def phis(Z: np.ndarray, k: int) -> list[np.ndarray]:
    """phi_0(Z)..phi_k(Z) from one expm of the augmented block matrix."""
    n = Z.shape[0]
    big = np.zeros((n * (k + 1), n * (k + 1)), dtype=np.result_type(Z, float))
    big[:n, :n] = Z
    for j in range(1, k + 1):
        big[(j - 1) * n:j * n, j * n:(j + 1) * n] = np.eye(n)
    e = expm(big)
    return [e[:n, j * n:(j + 1) * n] for j in range(k + 1)]


def etdrk4_weights(L: np.ndarray, h: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The six ETDRK4 weights of linear part L and step h (Cox and Matthews, phi form), each
    with its rounding scale: the same combination of the phi's absolute values, entry by
    entry, the size of the terms a combination like 4*phi3 - phi2 cancels."""
    p = phis(h * L, 4)
    q = phis(0.5 * h * L, 2)
    combos = [
        (1.0, [(1.0, p[0])]),
        (1.0, [(1.0, q[0])]),
        (0.5 * h, [(1.0, q[1])]),
        (h, [(1.0, p[1]), (-3.0, p[2]), (4.0, p[3])]),
        (2.0 * h, [(1.0, p[2]), (-2.0, p[3])]),
        (h, [(4.0, p[3]), (-1.0, p[2])]),
    ]
    return [(c * sum(k * m for k, m in terms), abs(c) * sum(abs(k) * np.abs(m) for k, m in terms))
            for c, terms in combos]


def block(l1: complex, l2: complex, J11: float = -44.1, J12: float = 1470.6) -> tuple:
    """A J of the finger's shape (J11, J12 as the default finger's) with eigenvalues l1, l2."""
    tr = (l1 + l2).real
    det = (l1 * l2).real
    J22 = tr - J11
    J21 = (J11 * J22 - det) / J12
    return J11, J12, J21, J22


def check_matrix_functions(J: tuple, h: float, rtol: float) -> float:
    """Worst error of the twelve model matrix functions for block J and step h, entry by entry
    in units of each entry's rounding scale (see etdrk4_weights); assert it is <= rtol."""
    J11, J12, J21, J22 = J
    L3 = np.array([[0.0, 1.0, 0.0], [0.0, J11, J12], [0.0, J21, J22]])
    got = _matrix_functions(J11, J12, J21, J22, h)
    assert got._fields == tuple(f"{n}{e}" for n in (*WEIGHT_NAMES, *(f"g{n}" for n in WEIGHT_NAMES))
                                for e in ("11", "12", "21", "22"))
    worst = 0.0
    for name, (ref, scale) in zip(WEIGHT_NAMES, etdrk4_weights(L3, h)):
        m11, m12, m21, m22 = (getattr(got, f"{name}{e}") for e in ("11", "12", "21", "22"))
        # the theta1 row: the model's divided differences g(J) give row 0 of f(L3) beyond
        # f(0); step() uses only the first row (g11, g12) of g(J), the second is not used
        g11, g12 = getattr(got, f"g{name}11"), getattr(got, f"g{name}12")
        pairs = {"(omega1, omega1)": (m11, 1, 1), "(omega1, tau_a)": (m12, 1, 2),
                 "(tau_a, omega1)": (m21, 2, 1), "(tau_a, tau_a)": (m22, 2, 2),
                 "(theta1, omega1)": (g11, 0, 1), "(theta1, tau_a)": (g12, 0, 2)}
        for entry, (value, r, c) in pairs.items():
            err = abs(value - ref[r, c]) / scale[r, c]
            assert err <= rtol, (f"{name}(hL3) {entry}: {value!r} against expm's {ref[r, c]!r}, "
                                 f"error {err:.3g} of the entry's scale > {rtol:g}")
            worst = max(worst, err)
    return worst


# --- the scalar functions: _phi and _etd_weights ------------------------------------------


def scalar_phis(z: complex) -> list[complex]:
    return [complex(p[0, 0]) for p in phis(np.array([[z]], dtype=complex), 4)]


Z_NEAR_RADIUS = [
    r * _SERIES_RADIUS * u
    for r in (1.0 - 1e-6, 1.0 + 1e-6, 0.5, 2.0)
    for u in (1.0, -1.0, cmath.exp(0.7j), cmath.exp(2.5j), 1j)
]


@pytest.mark.parametrize("z", Z_NEAR_RADIUS, ids=lambda z: f"{z:.4g}")
def test_phi_matches_expm_on_both_sides_of_the_series_radius(z):
    real = z.imag == 0.0
    arg = z.real if real else z
    got = _phi(arg, math.exp if real else cmath.exp)
    ref = scalar_phis(z)
    for k, (g, r) in enumerate(zip(got, ref)):
        assert abs(g - r) <= RTOL * abs(r), f"phi_{k}({z}) = {g}, expm gives {r}"


@pytest.mark.parametrize("z", [0.0999, 0.1001, -0.0999, -0.1001, 0.1999, 0.2001, -0.1999, -0.2001,
                               0.0999j - 0.001, -0.2001 + 0.0001j, -20.0, -0.22])
def test_etd_weights_match_expm_of_the_theta_block(z):
    """_etd_weights of one eigenvalue lambda: [0:6] are f(z), [6:12] (f(lambda) - f(0))/lambda,
    which is the (0, 1) entry of f applied to [[0, 1], [0, lambda]]."""
    h = 5e-3
    lam = z / h
    real = isinstance(z, float)
    got = _etd_weights(z, h, math.exp if real else cmath.exp)
    weights = etdrk4_weights(np.array([[0.0, 1.0], [0.0, lam]], dtype=complex), h)
    for i, (name, (ref, scale)) in enumerate(zip(WEIGHT_NAMES, weights)):
        for g, r, sc, what in ((got[i], ref[1, 1], scale[1, 1], f"{name}(z)"),
                               (got[6 + i], ref[0, 1], scale[0, 1], f"g{name}")):
            assert abs(g - r) <= RTOL * sc, f"{what} at z = {z}: {g} against expm's {r}"


# --- the 2x2 block: real and complex paths, the radius, a double eigenvalue --------------


def _default_block(theta: float, omega: float) -> tuple:
    rm = model.ReducedModel(model.FingerParameters())
    M, _, _, _, dPhi_dw = rm.terms(theta, omega)
    return -dPhi_dw / M, 1.0 / M, -rm.b, -rm.a


@pytest.mark.parametrize("theta, omega", [(0.0, 0.0), (1.0, 3.0), (-0.8, -5.0)])
def test_matrix_functions_of_the_default_finger(theta, omega):
    """The real path as the plant takes it: eigenvalues about -45 and -4000 1/s, 5 ms."""
    J = _default_block(theta, omega)
    disc = 0.25 * (J[0] + J[3]) ** 2 - (J[0] * J[3] - J[1] * J[2])
    assert disc > 0.0  # the real path
    check_matrix_functions(J, model.MAX_SUBSTEP, RTOL)


def _radius_cases() -> list:
    cases = []
    h = 5e-3
    for side in (1.0 - 1e-4, 1.0 + 1e-4):
        r = side * _SERIES_RADIUS / h  # |h*lambda| just inside / outside the radius
        # real: one eigenvalue at the radius, the other the stiff electrical mode
        cases.append(pytest.param((-r, -4000.0), h, id=f"real-z={-side * _SERIES_RADIUS:.5f}"))
        # real: the half-step functions e^(z/2) and phi(z/2) at their radius
        cases.append(pytest.param((-2 * r, -4000.0), h, id=f"real-z/2={-side * _SERIES_RADIUS:.5f}"))
        # complex pair on the radius, |z| = 0.1 (a lightly damped mode)
        cases.append(pytest.param((r * cmath.exp(2.3j), r * cmath.exp(-2.3j)), h,
                                  id=f"complex-|z|={side * _SERIES_RADIUS:.5f}"))
        cases.append(pytest.param((2 * r * cmath.exp(2.0j), 2 * r * cmath.exp(-2.0j)), h,
                                  id=f"complex-|z/2|={side * _SERIES_RADIUS:.5f}"))
    return cases


@pytest.mark.parametrize("eigenvalues, h", _radius_cases())
def test_matrix_functions_near_the_series_radius(eigenvalues, h):
    l1, l2 = eigenvalues
    J = block(l1, l2)
    disc = 0.25 * (J[0] + J[3]) ** 2 - (J[0] * J[3] - J[1] * J[2])
    assert (disc < 0.0) == (complex(l1).imag != 0.0)  # the path the case means to take
    check_matrix_functions(J, h, RTOL)


@pytest.mark.parametrize("eigenvalues", [
    (-45.0, -4000.0),  # the finger's real pair
    (-2000.0 + 3000.0j, -2000.0 - 3000.0j),  # complex, |z| = 18
    (-50.0 + 1470.0j, -50.0 - 1470.0j),  # law 1's lightly damped mode, |z| = 7.4
    (-10.0 + 5.0j, -10.0 - 5.0j),  # complex, both inside the series radius
    (-4000.0 + 0.1j, -4000.0 - 0.1j),  # complex, nearly real (split 2.5e-5, above 1e-6)
])
def test_matrix_functions_on_real_and_complex_paths(eigenvalues):
    check_matrix_functions(block(*eigenvalues), 5e-3, RTOL)


@pytest.mark.slow  # 36 cases against expm
@pytest.mark.parametrize("split", [0.0, 1e-9, 1e-7, 1e-6, 1e-5, 1e-3, -1e-7, -1e-5, -1e-3])
@pytest.mark.parametrize("mean", [-4000.0, -2000.0, -15.0, -0.5])
def test_matrix_functions_near_a_double_eigenvalue(mean, split):
    """A double eigenvalue (split 0), and pairs l = mean +- split*max(|mean|, 1) (negative
    split: the complex pair mean +- j*|split|*max(|mean|, 1)), below the model's own split (which it then
    replaces by its own), at it and above it, where the plain Sylvester formula is used."""
    d = split * max(abs(mean), 1.0)
    l1, l2 = (mean + d, mean - d) if split >= 0 else (mean + 1j * d, mean - 1j * d)
    h = 5e-3
    rtol = max(RTOL, DOUBLE_MARGIN * double_bound(mean, h))
    check_matrix_functions(block(l1, l2, J11=mean + 3.0), h, rtol)
