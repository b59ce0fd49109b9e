"""models/uav.py: the terms the Aerosonde defaults hide, the wind model, the trim's refusals (issue 24).

Table E.2 sets C_Lq, C_Dq, C_Ddelta_e, C_Y0, C_l0, C_n0, C_Yp, C_Yr and C_Ydelta_a to zero, so a
slip in any term they multiply (``b p / (2 V_a)`` written ``b p * 2 V_a``, ...) cannot show at
the defaults: here every one of them is set non-zero and the model is compared with the
independent term-by-term numpy equations of tests/test_uav.py (typed from [BM12] §5.1 and
shared/reference/aerosonde.md). The wind model ([BM12] §4.4) is checked against those same
equations evaluated at the air-relative velocity, with ω × v from the ground velocity.
"""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from gnc_sym.errors import DesignError
from gnc_sym.models import uav
from test_uav import TABLE, _random_state, bm_xdot   # the independent equations (tests/)

# the zero figures of Table E.2, made non-zero (model name, test_uav.TABLE name, value)
NONZERO = [("C_Lq", "C_Lq", 4.1), ("C_Dq", "C_Dq", 0.7), ("C_Ddelta_e", "C_Dde", 0.25),
           ("C_Y0", "C_Y0", 0.03), ("C_l0", "C_l0", 0.011), ("C_n0", "C_n0", -0.013),
           ("C_Yp", "C_Yp", 0.21), ("C_Yr", "C_Yr", 0.33), ("C_Ydelta_a", "C_Yda", 0.09)]


def test_terms_hidden_by_zero_figures_match_the_independent_equations():
    mdl = uav.uav_model()
    over = {k: v for k, _t, v in NONZERO}
    P = dict(TABLE, **{t: v for _k, t, v in NONZERO})
    rng = np.random.default_rng(11)
    for _ in range(10):
        x = _random_state(rng)
        ctrl = [rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                rng.uniform(0, 1)]
        np.testing.assert_allclose(mdl.xdot(x, ctrl, over), bm_xdot(x, ctrl, P),
                                   rtol=1e-12, atol=1e-10)


def test_every_figure_overridden_changes_the_model_as_the_equations_say():
    # each figure perturbed alone (+7 %, or +0.05 where it is zero) against the numpy equations
    mdl = uav.uav_model()
    rng = np.random.default_rng(12)
    x = _random_state(rng)
    ctrl = [0.1, -0.08, 0.12, 0.7]
    ren = {"b_w": "b", "c_w": "c", "e_os": "e", "M_stall": "M", "C_Lalpha": "C_La",
           "C_malpha": "C_ma", "C_Ldelta_e": "C_Lde", "C_Ddelta_e": "C_Dde",
           "C_mdelta_e": "C_mde", "C_Ybeta": "C_Yb", "C_lbeta": "C_lb", "C_nbeta": "C_nb",
           "C_Ydelta_a": "C_Yda", "C_ldelta_a": "C_lda", "C_ndelta_a": "C_nda",
           "C_Ydelta_r": "C_Ydr", "C_ldelta_r": "C_ldr", "C_ndelta_r": "C_ndr"}
    for name in mdl.param_names:
        t = ren.get(name, name)
        new = TABLE[t] * 1.07 if TABLE[t] else 0.05
        np.testing.assert_allclose(mdl.xdot(x, ctrl, {name: new}),
                                   bm_xdot(x, ctrl, dict(TABLE, **{t: new})),
                                   rtol=1e-12, atol=1e-10, err_msg=name)


def test_parameters_units_domains_and_the_unused_figures():
    mdl = uav.uav_model()
    unused = {"k_Tp", "k_Omega", "epsilon", "C_D0", "C_Dalpha"}
    assert set(mdl.param_names) == set(uav.aerosonde_params()) - unused
    assert mdl.state_names == uav.STATE_NAMES and mdl.input_names == uav.INPUT_NAMES
    assert mdl.output_names == ["V_a", "alpha", "beta"]
    dom = {v.name: v.domain for v in mdl.params}
    assert dom["m"] == "positive" and dom["Jxz"] == "real" and dom["C_Lalpha"] == "real"
    full = uav.aerosonde_params(with_units=True)
    assert full["m"] == (13.5, "kg", "mass") and full["epsilon"][0] == 0.1592
    assert full["C_D0"][0] == 0.03 and full["C_Dalpha"][0] == 0.30
    assert full["k_Tp"][0] == 0.0 and full["k_Omega"][0] == 0.0
    # a fresh copy each time
    a = uav.aerosonde_params()
    a["m"] = 1.0
    assert uav.aerosonde_params()["m"] == 13.5


def test_outputs_are_the_air_data_by_hand():
    mdl = uav.uav_model()
    x = [0, 0, 100, 20.0, 3.0, 4.0, 0.1, 0.2, 0.3, 0, 0, 0]
    y = np.array(mdl.h(x, [0, 0, 0, 0.5], mdl.param_values())).ravel()
    Va = math.sqrt(400 + 9 + 16)
    assert y == pytest.approx([Va, math.atan2(4, 20), math.asin(3 / Va)], rel=1e-14)


def test_air_data_numbers_and_symbols():
    Va, al, be = uav.air_data(3.0, 0.0, 4.0)
    assert (Va, al, be) == pytest.approx((5.0, math.atan2(4, 3), 0.0))
    assert isinstance(Va, float)
    Va, al, be = uav.air_data(-3.0, 2.0, -4.0)       # atan2, not atan: the quadrant counts
    assert al == pytest.approx(math.atan2(-4, -3)) and be == pytest.approx(math.asin(2 / Va))
    s = ca.SX.sym("s", 3)
    f = ca.Function("f", [s], list(uav.air_data(s[0], s[1], s[2])))
    assert [float(v) for v in f([-3.0, 2.0, -4.0])] == pytest.approx(
        [math.sqrt(29), math.atan2(-4, -3), math.asin(2 / math.sqrt(29))])


def _coeffs_numpy(a, P):
    """aerosonde.md typed again: σ, C_L, C_D, C_X, C_Z and the q, δ_e pairs."""
    M, a0 = P["M_stall"], P["alpha0"]
    e1, e2 = np.exp(-M * (a - a0)), np.exp(M * (a + a0))
    sig = (1 + e1 + e2) / ((1 + e1) * (1 + e2))
    lin = P["C_L0"] + P["C_Lalpha"] * a
    CL = (1 - sig) * lin + sig * 2 * np.sign(a) * np.sin(a) ** 2 * np.cos(a)
    CD = P["C_Dp"] + lin ** 2 / (np.pi * P["e_os"] * P["b_w"] ** 2 / P["S"])
    c, s = np.cos(a), np.sin(a)
    return {"sigma": sig, "C_L": CL, "C_D": CD, "C_X": -CD * c + CL * s, "C_Z": -CD * s - CL * c,
            "C_Xq": -P["C_Dq"] * c + P["C_Lq"] * s, "C_Zq": -P["C_Dq"] * s - P["C_Lq"] * c,
            "C_Xdelta_e": -P["C_Ddelta_e"] * c + P["C_Ldelta_e"] * s,
            "C_Zdelta_e": -P["C_Ddelta_e"] * s - P["C_Ldelta_e"] * c}


def test_aero_coefficients_numbers_symbols_and_nonzero_q_terms():
    P = dict(uav.aerosonde_params(), C_Lq=4.1, C_Dq=0.7, C_Ddelta_e=0.25)
    a = np.array([-0.7, -0.2, 0.0, 0.1, 0.4712, 0.9])
    got = uav.aero_coefficients(a, P)
    want = _coeffs_numpy(a, P)
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-13, atol=1e-15, err_msg=k)
    # far beyond stall the blend is the flat plate: σ -> 1, C_L -> 2 sign(α) sin²α cos α
    assert got["sigma"][-1] == pytest.approx(1.0, abs=1e-8)
    # symbolic α (and a symbolic parameter) give the same numbers
    s = ca.SX.sym("a")
    for PP in (P, dict(P, C_L0=ca.SX.sym("cl0"))):
        co = uav.aero_coefficients(s, PP)
        syms = [s] + ([PP["C_L0"]] if isinstance(PP["C_L0"], ca.SX) else [])
        f = ca.Function("f", syms, [co["C_L"], co["C_Z"], co["C_Xq"]])
        args = [0.1] + ([0.28] if len(syms) > 1 else [])
        assert [float(v) for v in f(*args)] == pytest.approx(
            [float(want["C_L"][3]), float(want["C_Z"][3]), float(want["C_Xq"][3])], rel=1e-13)


def test_stall_speed_against_an_independent_maximum_of_the_lift_curve():
    P = uav.aerosonde_params()
    res = minimize_scalar(lambda a: -_coeffs_numpy(a, P)["C_L"], bounds=(0.2, 0.8),
                          method="bounded", options={"xatol": 1e-10})
    vs = math.sqrt(2 * 13.5 * 9.81 / (1.2682 * 0.55 * -res.fun))
    assert uav.stall_speed() == pytest.approx(vs, rel=1e-7)
    # overrides are used: four times the mass doubles the stall speed
    assert uav.stall_speed({"m": 54.0}) == pytest.approx(2 * vs, rel=1e-7)


WIND = [2.0, -3.0, 0.5, 0.8, -0.4, 0.3]


def _Rzyx(phi, th, psi):
    c, s = np.cos, np.sin
    return np.array([
        [c(psi) * c(th), -s(psi) * c(phi) + c(psi) * s(th) * s(phi),
         s(psi) * s(phi) + c(psi) * c(phi) * s(th)],
        [s(psi) * c(th), c(psi) * c(phi) + s(phi) * s(th) * s(psi),
         -c(psi) * s(phi) + s(th) * s(psi) * c(phi)],
        [-s(th), c(th) * s(phi), c(th) * c(phi)]])


def _wind_xdot_numpy(x, ctrl, wind):
    """[BM12] §4.4: forces and moments from v_r = v_b − (Rᵀ w_s + w_g), ω × v from v_b."""
    x = np.asarray(x, float)
    vb, w_pqr = x[3:6], x[9:12]
    R = _Rzyx(*x[6:9])
    vr = vb - (R.T @ np.array(wind[:3]) + np.array(wind[3:]))
    xr = x.copy()
    xr[3:6] = vr
    fr, fb = bm_xdot(xr, ctrl), bm_xdot(x, ctrl)
    out = fb.copy()
    out[3:6] = fr[3:6] - np.cross(w_pqr, vb - vr)
    out[9:12] = fr[9:12]
    return out, vr, R @ vb


def test_wind_model_against_the_equations_at_the_air_relative_velocity():
    mdl = uav.uav_model(wind=True)
    assert mdl.input_names == uav.INPUT_NAMES + uav.WIND_INPUTS
    assert mdl.output_names == ["V_a", "alpha", "beta", "V_g", "chi"]
    rng = np.random.default_rng(13)
    for _ in range(6):
        x = _random_state(rng)
        ctrl = [rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                rng.uniform(0, 1)]
        wind = list(rng.normal(scale=3.0, size=6))
        want, vr, ned = _wind_xdot_numpy(x, ctrl, wind)
        np.testing.assert_allclose(mdl.xdot(x, ctrl + wind), want, rtol=1e-11, atol=1e-9)
        y = np.array(mdl.h(x, ctrl + wind, mdl.param_values())).ravel()
        Va = np.linalg.norm(vr)
        assert y == pytest.approx([Va, math.atan2(vr[2], vr[0]), math.asin(vr[1] / Va),
                                   np.linalg.norm(ned), math.atan2(ned[1], ned[0])], rel=1e-12)


def test_zero_wind_is_the_wind_free_model():
    a, b = uav.uav_model(), uav.uav_model(wind=True)
    x = _random_state(np.random.default_rng(14))
    ctrl = [0.05, 0.02, -0.03, 0.6]
    assert b.xdot(x, ctrl + [0.0] * 6) == pytest.approx(a.xdot(x, ctrl), rel=1e-14)


def test_trim_fields_altitude_overrides_and_as_dict():
    T = uav.trim(25.0, h=250.0)
    assert T.x[2] == 250.0 and T.x[0] == 0 and T.x[1] == 0
    assert T.x[3] == pytest.approx(25 * math.cos(T.alpha), rel=1e-15)
    assert T.x[5] == pytest.approx(25 * math.sin(T.alpha), rel=1e-15)
    assert T.x[7] == T.alpha and list(T.u[1:3]) == [0.0, 0.0]
    assert T.as_dict() == {"alpha": T.alpha, "theta": T.alpha, "delta_e": T.delta_e,
                           "delta_t": T.delta_t, "Va": 25.0, "residual": T.residual}
    # a heavier aircraft: the trim of the independent equations with m = 15
    H = uav.trim(25.0, p={"m": 15.0})
    xd = bm_xdot(H.x, H.u, dict(TABLE, m=15.0))
    target = np.zeros(12)
    target[0] = 25.0
    assert np.abs(xd - target).max() < 1e-9 and H.alpha > T.alpha
    # an explicit model is used; the wind model trims too (it failed with a CasADi shape error:
    # the inputs were built by position, four of them), in still air
    M = uav.trim(25.0, model=uav.uav_model(wind=True))
    assert M.alpha == pytest.approx(T.alpha, rel=1e-10)
    assert len(M.u) == 10 and M.u[0] == M.delta_e and M.u[3] == M.delta_t
    assert not M.u[1:3].any() and not M.u[4:].any()
    L = uav.trim(25.0, model=uav.uav_model(), p={"C_Lalpha": 3.0})
    assert L.alpha > T.alpha


def test_trim_refusal_boundaries_alpha_and_elevator():
    T = uav.trim(25.0)
    # |alpha| >= alpha_max is refused, strictly below is accepted
    with pytest.raises(DesignError, match="stall angle"):
        uav.trim(25.0, alpha_max=T.alpha)
    assert uav.trim(25.0, alpha_max=T.alpha * (1 + 1e-6)).alpha == pytest.approx(T.alpha)
    # |delta_e| > delta_e_max is refused, equal is accepted
    with pytest.raises(DesignError, match="delta_e"):
        uav.trim(25.0, delta_e_max=abs(T.delta_e) * (1 - 1e-6))
    assert uav.trim(25.0, delta_e_max=abs(T.delta_e)).delta_e == T.delta_e
    # the default elevator limit is 45 degrees: a trim needing |δe| ≈ 0.16 rad passes, 0.1 rad not
    with pytest.raises(DesignError, match=r"\|delta_e\| = 0\.109 rad > 0\.100 rad"):
        uav.trim(25.0, delta_e_max=0.1)


def test_input_and_state_units():
    # surfaces in rad, the throttle a fraction (no unit): [BM12] §4.1; states as Table 3.1
    mdl = uav.uav_model()
    assert {v.name: v.unit for v in mdl.inputs} == {"delta_e": "rad", "delta_a": "rad",
                                                     "delta_r": "rad", "delta_t": ""}
    assert {v.name: v.unit for v in mdl.states} == {
        "p_n": "m", "p_e": "m", "h": "m", "u": "m/s", "v": "m/s", "w": "m/s", "phi": "rad",
        "theta": "rad", "psi": "rad", "p": "rad/s", "q": "rad/s", "r": "rad/s"}
