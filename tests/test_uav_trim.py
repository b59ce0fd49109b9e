"""A second guard on the UAV physics: the level-flight trim from a force balance in WIND axes.

models/uav.py trims in body axes (u' = w' = q' = 0 on the 12-state model). Here the same flight
condition is solved from the textbook balance along and across the flight path ([BM12] §5.3 with
gamma = 0, phi = 0; the thrust T acts along the body x axis, alpha above the velocity):

    along the path:   T cos(alpha) - D = 0
    normal to it:     L + T sin(alpha) - m g = 0
    pitch moment:     C_m0 + C_malpha alpha + C_mdelta_e delta_e = 0   (q = 0)

with L = qbar S (C_L(alpha) + C_Ldelta_e delta_e), D = qbar S (C_D(alpha) + C_Ddelta_e delta_e),
qbar = rho Va^2 / 2 and T = rho S_prop C_prop ((k_motor delta_t)^2 - Va^2) / 2. delta_e follows
from the moment, T from the drag, and alpha is the root of one scalar equation (scipy brentq).
The figures are typed from shared/reference/aerosonde.md (Table E.2), not read from the model.
A 10 % error in the lift slope or a flipped gravity term moves alpha by percents.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from gnc_sym.models.uav import trim

# shared/reference/aerosonde.md, typed again
AERO = dict(m=13.5, g=9.81, rho=1.2682, S=0.55, b=2.8956, S_prop=0.2027, e=0.9, k_motor=80.0,
            C_prop=1.0, M=50.0, alpha0=0.4712, C_L0=0.28, C_Lalpha=3.45, C_m0=-0.02338,
            C_malpha=-0.38, C_Ldelta_e=-0.36, C_Ddelta_e=0.0, C_mdelta_e=-0.5, C_Dp=0.0437)


def _CL_CD(alpha, P):
    """Lift and drag coefficients with the stall blend of aerosonde.md."""
    M, a0 = P["M"], P["alpha0"]
    sigma = ((1 + math.exp(-M * (alpha - a0)) + math.exp(M * (alpha + a0)))
             / ((1 + math.exp(-M * (alpha - a0))) * (1 + math.exp(M * (alpha + a0)))))
    lin = P["C_L0"] + P["C_Lalpha"] * alpha
    CL = (1 - sigma) * lin + sigma * 2 * math.copysign(1.0, alpha) * math.sin(alpha) ** 2 \
        * math.cos(alpha)
    AR = P["b"] ** 2 / P["S"]
    CD = P["C_Dp"] + lin ** 2 / (math.pi * P["e"] * AR)
    return CL, CD


def wind_axes_trim(Va, P=AERO):
    """(alpha, delta_e, delta_t) of wings-level level flight at Va from the wind-axes balance."""
    qS = 0.5 * P["rho"] * Va ** 2 * P["S"]

    def parts(alpha):
        de = -(P["C_m0"] + P["C_malpha"] * alpha) / P["C_mdelta_e"]
        CL, CD = _CL_CD(alpha, P)
        L = qS * (CL + P["C_Ldelta_e"] * de)
        D = qS * (CD + P["C_Ddelta_e"] * de)
        T = D / math.cos(alpha)
        return de, L, T

    def normal(alpha):
        de, L, T = parts(alpha)
        return L + T * math.sin(alpha) - P["m"] * P["g"]

    alpha = brentq(normal, -0.2, 0.4, xtol=1e-15, rtol=1e-15)
    de, _, T = parts(alpha)
    dt = math.sqrt(2 * T / (P["rho"] * P["S_prop"] * P["C_prop"]) + Va ** 2) / P["k_motor"]
    return alpha, de, dt


# the same balance, solved once and written down (alpha rad, delta_e rad, delta_t)
PINNED = {25.0: (0.08232095297, -0.1093239243, 0.3335225930),
          35.0: (0.003490156301, -0.04941251879, 0.4638209767)}


@pytest.mark.parametrize("Va", [25.0, 35.0])
def test_trim_equals_the_wind_axes_balance(Va):
    alpha, de, dt = wind_axes_trim(Va)
    T = trim(Va)
    assert T.alpha == pytest.approx(alpha, rel=1e-9, abs=1e-12)
    assert T.delta_e == pytest.approx(de, rel=1e-9, abs=1e-12)
    assert T.delta_t == pytest.approx(dt, rel=1e-9)
    assert T.theta == pytest.approx(alpha, rel=1e-9, abs=1e-12)   # gamma = 0
    np.testing.assert_allclose([T.alpha, T.delta_e, T.delta_t], PINNED[Va], rtol=1e-8)
    np.testing.assert_allclose([alpha, de, dt], PINNED[Va], rtol=1e-8)


@pytest.mark.parametrize("Va", [25.0, 35.0])
def test_the_balance_is_sensitive_to_lift_slope_and_gravity(Va):
    """The guard has teeth: the perturbed physics gives a trim far outside the tolerance above."""
    alpha, de, dt = wind_axes_trim(Va)
    a_slope, _, _ = wind_axes_trim(Va, dict(AERO, C_Lalpha=1.1 * AERO["C_Lalpha"]))
    assert abs(a_slope - alpha) > 1e-3 * abs(alpha)
    a_heavy, _, dt_heavy = wind_axes_trim(Va, dict(AERO, g=1.1 * AERO["g"]))
    assert abs(a_heavy - alpha) > 1e-3 * abs(alpha) and dt_heavy > dt
    # and the model, given the perturbed lift slope, follows the balance there too
    T = trim(Va, p={"C_Lalpha": 1.1 * AERO["C_Lalpha"]})
    assert T.alpha == pytest.approx(a_slope, rel=1e-9)
