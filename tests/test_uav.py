"""The Aerosonde model against an independent numpy evaluation of Beard & McLain's equations.

The equations below are written out by hand from [BM12] §5.1 (the exam's Problem 2 model with
ERRATA 12-14) and the figures are typed again from docs/reference/aerosonde.md (Table E.2), so a
typo in models/uav.py shows up as a mismatch.
"""
import math

import numpy as np
import pytest

from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.models.uav import aerosonde_params, stall_speed, trim, uav_model

# Table E.2 again, typed independently
TABLE = dict(
    m=13.5, Jx=0.8244, Jy=1.135, Jz=1.759, Jxz=0.1204, S=0.55, b=2.8956, c=0.18994, S_prop=0.2027,
    e=0.9, rho=1.2682, g=9.81, k_motor=80, C_prop=1.0, M=50, alpha0=0.4712,
    C_L0=0.28, C_m0=-0.02338, C_La=3.45, C_ma=-0.38, C_Lq=0, C_Dq=0, C_mq=-3.6, C_Lde=-0.36,
    C_Dde=0, C_mde=-0.5, C_Dp=0.0437,
    C_Y0=0, C_l0=0, C_n0=0, C_Yb=-0.98, C_lb=-0.12, C_nb=0.25, C_Yp=0, C_lp=-0.26, C_np=0.022,
    C_Yr=0, C_lr=0.14, C_nr=-0.35, C_Yda=0, C_lda=0.08, C_nda=0.06, C_Ydr=-0.17, C_ldr=0.105,
    C_ndr=-0.032)


def bm_xdot(x, ctrl, P=TABLE):
    """Beard & McLain 12-state equations, written out term by term (no matrices)."""
    pn, pe, h, u, v, w, phi, th, psi, p, q, r = x
    de, da, dr, dt = ctrl
    m, g, rho, S, b, c = P["m"], P["g"], P["rho"], P["S"], P["b"], P["c"]
    Jx, Jy, Jz, Jxz = P["Jx"], P["Jy"], P["Jz"], P["Jxz"]
    G = Jx * Jz - Jxz ** 2
    G1 = Jxz * (Jx - Jy + Jz) / G
    G2 = (Jz * (Jz - Jy) + Jxz ** 2) / G
    G3, G4 = Jz / G, Jxz / G
    G5, G6 = (Jz - Jx) / Jy, Jxz / Jy
    G7 = ((Jx - Jy) * Jx + Jxz ** 2) / G
    G8 = Jx / G
    Va = math.sqrt(u * u + v * v + w * w)
    al = math.atan2(w, u)
    be = math.asin(v / Va)
    M, a0 = P["M"], P["alpha0"]
    sig = ((1 + math.exp(-M * (al - a0)) + math.exp(M * (al + a0)))
           / ((1 + math.exp(-M * (al - a0))) * (1 + math.exp(M * (al + a0)))))
    CL = ((1 - sig) * (P["C_L0"] + P["C_La"] * al)
          + sig * 2 * np.sign(al) * math.sin(al) ** 2 * math.cos(al))
    AR = b * b / S
    CD = P["C_Dp"] + (P["C_L0"] + P["C_La"] * al) ** 2 / (math.pi * P["e"] * AR)
    sa, cA = math.sin(al), math.cos(al)
    CX = -CD * cA + CL * sa
    CXq = -P["C_Dq"] * cA + P["C_Lq"] * sa
    CXde = -P["C_Dde"] * cA + P["C_Lde"] * sa
    CZ = -CD * sa - CL * cA
    CZq = -P["C_Dq"] * sa - P["C_Lq"] * cA
    CZde = -P["C_Dde"] * sa - P["C_Lde"] * cA
    Cp = {k: G3 * P["C_l" + k] + G4 * P["C_n" + k] for k in ("0", "b", "p", "r", "da", "dr")}
    Cr = {k: G4 * P["C_l" + k] + G8 * P["C_n" + k] for k in ("0", "b", "p", "r", "da", "dr")}
    sf, cf, st, ct, ss, cs = (math.sin(phi), math.cos(phi), math.sin(th), math.cos(th),
                              math.sin(psi), math.cos(psi))
    k = rho * Va ** 2 * S / (2 * m)
    return np.array([
        ct * cs * u + (sf * st * cs - cf * ss) * v + (cf * st * cs + sf * ss) * w,
        ct * ss * u + (sf * st * ss + cf * cs) * v + (cf * st * ss - sf * cs) * w,
        u * st - v * sf * ct - w * cf * ct,
        r * v - q * w - g * st + k * (CX + CXq * c * q / (2 * Va) + CXde * de)
        + rho * P["S_prop"] * P["C_prop"] / (2 * m) * ((P["k_motor"] * dt) ** 2 - Va ** 2),
        p * w - r * u + g * ct * sf + k * (P["C_Y0"] + P["C_Yb"] * be + P["C_Yp"] * b * p / (2 * Va)
                                           + P["C_Yr"] * b * r / (2 * Va) + P["C_Yda"] * da
                                           + P["C_Ydr"] * dr),
        q * u - p * v + g * ct * cf + k * (CZ + CZq * c * q / (2 * Va) + CZde * de),
        p + q * sf * math.tan(th) + r * cf * math.tan(th),
        q * cf - r * sf,
        q * sf / ct + r * cf / ct,
        G1 * p * q - G2 * q * r + 0.5 * rho * Va ** 2 * S * b * (
            Cp["0"] + Cp["b"] * be + Cp["p"] * b * p / (2 * Va) + Cp["r"] * b * r / (2 * Va)
            + Cp["da"] * da + Cp["dr"] * dr),
        G5 * p * r - G6 * (p * p - r * r) + rho * Va ** 2 * S * c / (2 * Jy) * (
            P["C_m0"] + P["C_ma"] * al + P["C_mq"] * c * q / (2 * Va) + P["C_mde"] * de),
        G7 * p * q - G1 * q * r + 0.5 * rho * Va ** 2 * S * b * (
            Cr["0"] + Cr["b"] * be + Cr["p"] * b * p / (2 * Va) + Cr["r"] * b * r / (2 * Va)
            + Cr["da"] * da + Cr["dr"] * dr),
    ])


def _random_state(rng):
    return np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(50, 300),
                     rng.uniform(15, 40), rng.uniform(-5, 5), rng.uniform(-6, 6),
                     rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6), rng.uniform(-3, 3),
                     rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)])


def test_figures_match_table():
    P = aerosonde_params()
    ren = {"b": "b_w", "c": "c_w", "e": "e_os", "M": "M_stall", "C_La": "C_Lalpha",
           "C_ma": "C_malpha", "C_Lde": "C_Ldelta_e", "C_Dde": "C_Ddelta_e", "C_mde": "C_mdelta_e"}
    for k, v in TABLE.items():
        name = ren.get(k, k)
        for short, long_ in (("Yb", "Ybeta"), ("lb", "lbeta"), ("nb", "nbeta"),
                             ("da", "delta_a"), ("dr", "delta_r")):
            if name.startswith("C_") and name.endswith(short) and name not in P:
                name = name[: -len(short)] + long_
        assert P[name] == pytest.approx(v, abs=0), name


def test_xdot_matches_independent_equations():
    mdl = uav_model()
    rng = np.random.default_rng(4)
    for _ in range(25):
        x = _random_state(rng)
        ctrl = [rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                rng.uniform(0, 1)]
        ours = mdl.xdot(x, ctrl)
        ref = bm_xdot(x, ctrl)
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-10)


def test_xdot_with_parameter_override():
    mdl = uav_model()
    rng = np.random.default_rng(5)
    x = _random_state(rng)
    ctrl = [0.1, 0.05, -0.02, 0.6]
    P = dict(TABLE, m=11.0, C_La=3.0)
    np.testing.assert_allclose(mdl.xdot(x, ctrl, {"m": 11.0, "C_Lalpha": 3.0}), bm_xdot(x, ctrl, P),
                               rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("Va", [20.0, 25.0, 35.0, 45.0])
def test_trim_residual_and_physics(Va):
    T = trim(Va)
    assert T.residual < 1e-10
    # independent check of the trim with the hand-written equations
    xd = bm_xdot(T.x, T.u)
    target = np.zeros(12)
    target[0] = Va
    assert np.abs(xd - target).max() < 1e-10
    assert T.theta == T.alpha
    assert 0 < T.delta_t < 1
    assert math.hypot(T.x[3], T.x[5]) == pytest.approx(Va, rel=1e-14)


def test_trim_far_below_stall_is_refused():
    assert 10 < stall_speed() < 20
    with pytest.raises(DesignError, match="stall"):
        trim(5.0)
    with pytest.raises(DesignError, match="throttle"):
        trim(150.0)


@pytest.mark.parametrize("bad", [0.0, -3.0, "x", float("nan")])
def test_trim_bad_airspeed(bad):
    with pytest.raises(ParameterError, match="Va"):
        trim(bad)
