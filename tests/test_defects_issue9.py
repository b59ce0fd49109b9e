"""Defects found against python-control and MSS (issue 9), each kept as a test."""
import math

import numpy as np
import pytest

from gnc_sym.design import is_weight_detectable, lqr
from gnc_sym.errors import DesignError, GncError
from gnc_sym.guidance import crab_angle_current


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.mark.parametrize("theta", [0.0, 0.30, 0.35, 1.0, 2.5])
@pytest.mark.parametrize("lam1", [1.0, 0.0])
def test_lqr_refuses_unweighted_unstable_mode_in_any_basis(theta, lam1):
    """A = R diag(lam1, -2) R^T, Q = R diag(0, 1) R^T: the mode lam1 >= 0 along R e1 has no weight
    (Q R e1 = 0 exactly), so (A, Q) is not detectable in any rotated basis (PBH, by hand)."""
    Rm = _rot(theta)
    A = Rm @ np.diag([lam1, -2.0]) @ Rm.T
    Q = Rm @ np.diag([0.0, 1.0]) @ Rm.T
    B = np.array([[1.0], [0.5]])
    assert not is_weight_detectable(A, Q)
    with pytest.raises(DesignError, match="not detectable"):
        lqr(A, B, Q, np.eye(1))


def test_lqr_accepts_weighted_mode_and_matches_scalar_riccati():
    """Scalar closed form: a x + b u, q, r: S = r (a + sqrt(a^2 + b^2 q / r)) / b^2."""
    a, b, q, r = 1.0, 2.0, 3.0, 0.5
    K, S, E = lqr([[a]], [[b]], [[q]], [[r]])
    S_hand = r * (a + math.sqrt(a * a + b * b * q / r)) / b**2
    assert S[0, 0] == pytest.approx(S_hand, rel=1e-12)
    assert E[0].real == pytest.approx(-math.sqrt(a * a + b * b * q / r), rel=1e-12)


def test_lqr_random_non_detectable_pairs_are_all_refused():
    """Random (A, Q) with an unstable eigenvector v of A and Q = W^T W, W v = 0 (by construction):
    never detectable. Before the fix 24 of 50 such pairs were accepted."""
    rng = np.random.default_rng(7)
    refused = 0
    for _ in range(50):
        n = int(rng.integers(2, 6))
        V = rng.standard_normal((n, n))
        lam = -rng.uniform(0.5, 3.0, n)
        lam[0] = rng.uniform(0.0, 2.0)           # one mode on or right of the axis
        A = V @ np.diag(lam) @ np.linalg.inv(V)
        v = V[:, 0] / np.linalg.norm(V[:, 0])
        W = rng.standard_normal((n - 1, n))
        W -= np.outer(W @ v, v)                  # W v = 0
        Q = W.T @ W
        B = rng.standard_normal((n, 1))
        try:
            lqr(A, B, Q, np.eye(1))
        except DesignError:
            refused += 1
    assert refused == 50


def test_crab_angle_refuses_current_that_sets_the_vessel_backwards():
    """chi_d = 0, U_r = 2, current 3 m/s from ahead (V_N = -3): beta = 0 but the ground speed
    along the course is 2 - 3 < 0. A current 1 m/s from ahead is fine (ground speed 1 m/s)."""
    with pytest.raises(GncError, match="backwards"):
        crab_angle_current(0.0, 2.0, -3.0, 0.0)
    assert crab_angle_current(0.0, 2.0, -1.0, 0.0) == 0.0
    # cross and head current: beta = asin(1/2) = 30 deg, U_r cos beta = sqrt(3) = 1.732 > 1.5
    assert crab_angle_current(0.0, 2.0, -1.5, 1.0) == pytest.approx(math.pi / 6, rel=1e-12)
    with pytest.raises(GncError, match="backwards"):
        crab_angle_current(0.0, 2.0, -1.8, 1.0)   # 1.732 - 1.8 < 0
