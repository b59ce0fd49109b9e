"""Mutation-score tests of gnc_sym/fixedwing.py (issue 24).

Independent sources: the inertia constants of [BM12] §3.3 worked in exact rational arithmetic
(fractions) for a made-up inertia whose every difference is distinct, so no Γ_i can be confused
with another, and the Aerosonde values of Table E.2 (shared/reference/aerosonde.md) typed here.
"""
from fractions import Fraction as F

import casadi as ca
import pytest

from gnc_sym import fixedwing as fw


def test_inertia_constants_exact_rationals():
    Jx, Jy, Jz, Jxz = F(2), F(3), F(7), F(1, 2)
    G = Jx * Jz - Jxz ** 2                                    # 14 - 1/4 = 55/4
    want = {"Gamma": F(55, 4),
            "Gamma1": F(1, 2) * (2 - 3 + 7) / G,              # 3 / (55/4) = 12/55
            "Gamma2": (7 * (7 - 3) + F(1, 4)) / G,            # (113/4)/(55/4) = 113/55
            "Gamma3": 7 / G, "Gamma4": F(1, 2) / G,           # 28/55, 2/55
            "Gamma5": F(7 - 2, 3), "Gamma6": F(1, 6),
            "Gamma7": ((2 - 3) * 2 + F(1, 4)) / G,            # (-7/4)/(55/4) = -7/55
            "Gamma8": 2 / G}                                  # 8/55
    assert want["Gamma1"] == F(12, 55) and want["Gamma7"] == F(-7, 55)
    got = fw.inertia_constants(Jx, Jy, Jz, Jxz)
    assert got == want


def test_inertia_constants_aerosonde_and_casadi():
    Jx, Jy, Jz, Jxz = 0.8244, 1.135, 1.759, 0.1204
    G = 0.8244 * 1.759 - 0.1204 ** 2
    num = fw.inertia_constants(Jx, Jy, Jz, Jxz)
    assert num["Gamma"] == pytest.approx(G, rel=1e-15)
    assert num["Gamma3"] == pytest.approx(1.759 / G) and num["Gamma8"] == pytest.approx(0.8244 / G)
    s = [ca.SX.sym(n) for n in ("Jx", "Jy", "Jz", "Jxz")]
    out = fw.inertia_constants(*s)
    f = ca.Function("f", s, list(out.values()))
    for k, v in zip(out, f(Jx, Jy, Jz, Jxz)):
        assert float(v) == pytest.approx(num[k], rel=1e-14), k


import math

import numpy as np

from gnc_sym.errors import DesignError, ParameterError

# made-up chapter-5 coefficients, negative control effectiveness where the sign matters
A = dict(a_phi1=3.0, a_phi2=-40.0, a_theta1=2.0, a_theta2=5.0, a_theta3=-30.0, a_V1=0.5,
         a_V2=8.0, a_V3=9.8, a_beta1=0.6, a_beta2=-0.2)
D = dict(delta_a_max=0.5, e_phi_max=0.25, delta_r_max=0.4, e_beta_max=0.1, delta_e_max=0.6,
         e_theta_max=0.2, zeta_phi=0.5, zeta_beta=0.8, zeta_theta=0.6, W_chi=4.0, zeta_chi=1.0,
         W_h=10.0, zeta_h=0.5, W_V2=5.0, zeta_V2=1.0, omega_n_V=2.0, zeta_V=0.5)


def test_loop_closure_with_negative_effectiveness_by_hand():
    des = fw.successive_loop_closure(A, 20.0, **D)
    k = des.gains
    # roll: k_p = 0.5/0.25 * sign(-40) = -2; wn^2 = 40 * 2 = 80; k_d = (2*0.5*sqrt80 - 3)/(-40)
    assert k["k_p_phi"] == -2.0 and des.omega_n["phi"] == pytest.approx(math.sqrt(80))
    assert k["k_d_phi"] == pytest.approx((math.sqrt(80) - 3.0) / -40.0)
    # course with Vg = Va = 20 by default: wn = sqrt80/4, k_p = 2 wn 20/9.81, k_i = wn^2 20/9.81
    assert des.Vg == 20.0
    assert k["k_p_chi"] == pytest.approx(2 * math.sqrt(80) / 4 * 20 / 9.81)
    assert k["k_i_chi"] == pytest.approx(5.0 * 20 / 9.81)
    # sideslip: k_p = -4; wn = (0.6 + 0.8)/(1.6) = 0.875; k_i = 0.875^2 / (-0.2)
    assert k["k_p_beta"] == -4.0 and k["k_i_beta"] == pytest.approx(0.875 ** 2 / -0.2)
    # pitch: k_p = -3, wn^2 = 5 + 30*3 = 95, K_DC = 90/95
    assert k["k_p_theta"] == pytest.approx(-3.0) and des.omega_n["theta"] == pytest.approx(math.sqrt(95))
    assert k["k_d_theta"] == pytest.approx((1.2 * math.sqrt(95) - 2.0) / -30.0)
    assert des.K_theta_DC == pytest.approx(90 / 95)
    assert k["k_p_V"] == pytest.approx((2.0 - 0.5) / 8.0) and k["k_i_V"] == pytest.approx(0.5)
    # the poles: roots of each loop's polynomial by hand
    assert np.sort_complex(des.poles["roll"]) == pytest.approx(
        np.sort_complex(np.roots([1, math.sqrt(80), 80])))
    assert np.sort_complex(des.poles["pitch"]) == pytest.approx(
        np.sort_complex(np.roots([1, 1.2 * math.sqrt(95), 95])))
    assert np.sort_complex(des.poles["sideslip"]) == pytest.approx(
        np.sort_complex(np.roots([1, 1.4, 0.875 ** 2])))
    wc = math.sqrt(80) / 4
    assert np.sort_complex(des.poles["course"]) == pytest.approx(
        np.sort_complex(np.roots([1, 2 * wc, wc ** 2])))
    wh = math.sqrt(95) / 10
    assert np.sort_complex(des.poles["altitude"]) == pytest.approx(
        np.sort_complex(np.roots([1, wh, wh ** 2])))
    wv = math.sqrt(95) / 5
    assert np.sort_complex(des.poles["airspeed_pitch"]) == pytest.approx(
        np.sort_complex(np.roots([1, 2 * wv, wv ** 2])))
    assert np.sort_complex(des.poles["airspeed_throttle"]) == pytest.approx(
        np.sort_complex(np.roots([1, 2.0, 4.0])))
    # the complex pole with Im >= 0 first
    assert des.poles["roll"][0].imag > 0 and des.poles["roll"][1].imag < 0
    assert des.notes == []
    d = des.as_dict()
    assert d["Va"] == 20.0 and d["Vg"] == 20.0 and d["gains"]["k_p_phi"] == -2.0
    assert d["K_theta_DC"] == pytest.approx(90 / 95) and len(d["poles"]["roll"]) == 2


def test_loop_closure_refusals_and_notes():
    with pytest.raises(ParameterError, match="'a_V3': is a chapter-5 coefficient"):
        fw.successive_loop_closure({k: v for k, v in A.items() if k != "a_V3"}, 20.0)
    for n in ("a_phi2", "a_theta3", "a_beta2", "a_V2"):
        with pytest.raises(DesignError, match=f"{n} = 0"):
            fw.successive_loop_closure({**A, n: 0.0}, 20.0)
    # pitch omega_n^2 = -100 + 30 * 3 = -10 <= 0, and exactly 0 (-90 + 90)
    with pytest.raises(DesignError, match="pitch loop omega_n"):
        fw.successive_loop_closure({**A, "a_theta2": -100.0}, 20.0, **D)
    with pytest.raises(DesignError, match="pitch loop omega_n"):
        fw.successive_loop_closure({**A, "a_theta2": -90.0}, 20.0, **D)
    with pytest.raises(ParameterError, match="'Vg'"):
        fw.successive_loop_closure(A, 20.0, Vg=0.0)
    with pytest.raises(ParameterError, match="'Va'"):
        fw.successive_loop_closure(A, -1.0)
    # a_beta1 + a_beta2 k_p_beta = -0.8 + (-0.2)(-4) = 0: the sideslip note
    des = fw.successive_loop_closure({**A, "a_beta1": -0.8}, 20.0, **D)
    assert des.notes and "sideslip" in des.notes[0]
    des = fw.successive_loop_closure(A, 20.0, Vg=10.0, **D)
    assert des.gains["k_i_chi"] == pytest.approx(5.0 * 10 / 9.81)


def _outputs(m, x, u):
    y = np.array(m.h(m.state_vector(x), m.input_vector(u), m.param_values())).ravel()
    return dict(zip(m.output_names, y)), dict(zip(m.state_names, m.xdot(x, u)))


TRIM = {"theta": 0.05, "delta_e": -0.02, "delta_t": 0.6}


def test_autopilot_laws_by_hand_altitude_and_sideslip():
    des = fw.successive_loop_closure(A, 20.0, **D)
    k = des.gains
    ap = fw.autopilot(des, trim=TRIM)
    assert ap.state_names == ["z_chi", "z_beta", "z_h", "z_V"]
    u = dict(chi_c=0.01, h_c=100.2, Va_c=20.1, chi=0.0, phi=0.001, p=0.002, beta=0.001,
             theta=0.05, q=0.001, h=100.0, V_a=20.0)
    x = dict(z_chi=0.0, z_beta=0.0, z_h=0.0, z_V=0.0)
    y, xd = _outputs(ap, x, u)
    phi_c = k["k_p_chi"] * 0.01
    assert y["phi_c"] == pytest.approx(phi_c)
    assert y["delta_a"] == pytest.approx(k["k_p_phi"] * (phi_c - 0.001) - k["k_d_phi"] * 0.002)
    assert y["delta_r"] == pytest.approx(-k["k_p_beta"] * 0.001)
    th_c = 0.05 + k["k_p_h"] * 0.2
    assert y["theta_c"] == pytest.approx(th_c)
    assert y["delta_e"] == pytest.approx(-0.02 + k["k_p_theta"] * (th_c - 0.05) - k["k_d_theta"] * 0.001)
    assert y["delta_t"] == pytest.approx(0.6 + k["k_p_V"] * 0.1)
    assert xd == pytest.approx({"z_chi": 0.01, "z_beta": -0.001, "z_h": 0.2, "z_V": 0.1})
    # far off: every output at its limit; the course error across the cut is small
    u2 = dict(u, chi_c=3.1, chi=-3.1, h_c=1e4, Va_c=60.0, beta=-1.0, phi=-2.0)
    y2, xd2 = _outputs(ap, x, u2)
    assert y2["phi_c"] == pytest.approx(-D.get("phi_max", 30 * math.pi / 180))   # ssa(6.2) < 0
    assert xd2["z_chi"] == 0.0        # saturated low, e < 0 drives further into it: frozen
    assert y2["theta_c"] == pytest.approx(20 * math.pi / 180) and xd2["z_h"] == 0.0
    assert y2["delta_t"] == 1.0 and xd2["z_V"] == 0.0
    assert abs(y2["delta_a"]) == pytest.approx(0.5) and abs(y2["delta_r"]) == pytest.approx(0.4)
    assert abs(y2["delta_e"]) == pytest.approx(0.6)


def test_autopilot_airspeed_from_pitch_and_yaw_damper_by_hand():
    des = fw.successive_loop_closure(A, 20.0, **D)
    k = des.gains
    ap = fw.autopilot(des, trim=TRIM, pitch_holds="airspeed", yaw="damper")
    assert ap.state_names == ["z_chi", "x_wo", "z_V2"]
    assert "r" in ap.input_names and "beta" not in ap.input_names
    u = dict(chi_c=0.0, h_c=0.0, Va_c=20.1, chi=0.0, phi=0.0, p=0.0, r=0.05,
             theta=0.05, q=0.0, h=0.0, V_a=20.0)
    x = dict(z_chi=0.0, x_wo=0.01, z_V2=0.0)
    y, xd = _outputs(ap, x, u)
    # damper: delta_r = k_r (r - x_wo) = 0.2 * 0.04; x_wo' = p_wo (r - x_wo) = 0.45 * 0.04
    assert y["delta_r"] == pytest.approx(0.2 * 0.04) and xd["x_wo"] == pytest.approx(0.45 * 0.04)
    th_c = 0.05 + k["k_p_V2"] * 0.1
    assert y["theta_c"] == pytest.approx(th_c) and xd["z_V2"] == pytest.approx(0.1)
    assert y["delta_t"] == pytest.approx(0.6)         # throttle held at trim
    assert y["delta_e"] == pytest.approx(-0.02 + k["k_p_theta"] * (th_c - 0.05))
    # a trim throttle above 1 is clipped
    ap2 = fw.autopilot(des, trim={**TRIM, "delta_t": 1.4}, pitch_holds="airspeed")
    y2, _ = _outputs(ap2, dict(z_chi=0.0, z_beta=0.0, z_V2=0.0), {**{k_: v for k_, v in u.items() if k_ != "r"}, "beta": 0.0})
    assert y2["delta_t"] == 1.0
    # default trim: delta_t* = 0.5, theta* = delta_e* = 0
    ap3 = fw.autopilot(des)
    y3, _ = _outputs(ap3, dict(z_chi=0.0, z_beta=0.0, z_h=0.0, z_V=0.0),
                     dict(chi_c=0.0, h_c=0.0, Va_c=20.0, chi=0.0, phi=0.0, p=0.0, beta=0.0,
                          theta=0.0, q=0.0, h=0.0, V_a=20.0))
    assert y3["delta_t"] == 0.5 and y3["theta_c"] == 0.0 and y3["delta_e"] == 0.0
    with pytest.raises(ParameterError, match="'pitch_holds'"):
        fw.autopilot(des, pitch_holds="speed")
    with pytest.raises(ParameterError, match="'yaw'"):
        fw.autopilot(des, yaw="rudder")


def test_design_defaults_are_the_published_ones():
    # the defaults the design reports (LoopDesign.params, the CLI's JSON), typed here in the
    # units a user reads them: degrees for limits, plain numbers for dampings and separations
    deg = math.pi / 180
    want = dict(delta_a_max=45 * deg, e_phi_max=15 * deg, zeta_phi=0.707, W_chi=8.0,
                zeta_chi=1.0, delta_r_max=30 * deg, e_beta_max=10 * deg, zeta_beta=0.707,
                delta_e_max=45 * deg, e_theta_max=10 * deg, zeta_theta=0.707, W_h=15.0,
                zeta_h=0.9, W_V2=10.0, zeta_V2=0.9, omega_n_V=1.0, zeta_V=0.9, phi_max=30 * deg,
                k_r=0.2, p_wo=0.45, theta_max=20 * deg)
    des = fw.successive_loop_closure(A, 20.0)
    assert des.params == pytest.approx(want, rel=1e-15) and set(des.params) == set(want)
    # and they are what the gains were computed with
    assert des.gains == pytest.approx(fw.successive_loop_closure(A, 20.0, **want).gains)


def test_exact_coefficients_off_trim_by_finite_differences_of_the_flow():
    """At a sideslipping, pitching point the air-data rates by nested central differences: in
    time along the body-axis flow (β = asin(v/V_a), V_a = |(u, v, w)|), then in the variable."""
    from gnc_sym.models.uav import trim, uav_model

    plant = uav_model()
    tr = trim(25.0, model=plant)
    names = plant.state_names
    Va0, al0, be0 = 24.0, 0.08, 0.12
    base = dict(zip(names, np.array(tr.x, dtype=float)))
    base.update(p=0.05, q=-0.03, r=0.04, phi=0.1)
    u0 = np.array(tr.u, dtype=float)

    def state(Va, al, be):
        x = dict(base, u=Va * math.cos(al) * math.cos(be), v=Va * math.sin(be),
                 w=Va * math.sin(al) * math.cos(be))
        return np.array([x[n] for n in names])

    def air(x):
        u, v, w = x[names.index("u")], x[names.index("v")], x[names.index("w")]
        Va = math.sqrt(u * u + v * v + w * w)
        return Va, math.asin(v / Va)

    def rate(x, uu, which, eps=1e-5):
        f = plant.xdot(x, uu)
        return (air(x + eps * f)[which] - air(x - eps * f)[which]) / (2 * eps)

    d = 1e-4
    x0 = state(Va0, al0, be0)
    ex = fw.tf_coefficients_exact(plant, x0, u0)
    a_beta1 = -(rate(state(Va0, al0, be0 + d), u0, 1) - rate(state(Va0, al0, be0 - d), u0, 1)) / (2 * d)
    a_V1 = -(rate(state(Va0 + d, al0, be0), u0, 0) - rate(state(Va0 - d, al0, be0), u0, 0)) / (2 * d)
    ir = plant.input_names.index("delta_r")
    up, um = u0.copy(), u0.copy()
    up[ir] += d
    um[ir] -= d
    a_beta2 = (rate(x0, up, 1) - rate(x0, um, 1)) / (2 * d)
    assert ex["a_beta1"] == pytest.approx(a_beta1, rel=1e-4)
    assert ex["a_V1"] == pytest.approx(a_V1, rel=1e-4)
    assert ex["a_beta2"] == pytest.approx(a_beta2, rel=1e-4)


def test_autopilot_units_carry_through():
    # angles in rad, the throttle a fraction (no unit), gains as they come; interconnect checks
    # these units against the plant's, so a wrong one is a real wiring fault
    ap = fw.autopilot(fw.successive_loop_closure(A, 20.0), trim=TRIM)
    unit = {v.name: v.unit for v in ap.params + ap.inputs + ap.states}
    assert unit["theta_trim"] == "rad" and unit["delta_e_trim"] == "rad"
    assert unit["delta_t_trim"] == ""
    assert all(unit[n] == "rad" for n in ("delta_a_max", "delta_r_max", "delta_e_max",
                                          "phi_max", "theta_max"))
    assert (unit["chi_c"], unit["h_c"], unit["Va_c"], unit["p"], unit["V_a"]) == (
        "rad", "m", "m/s", "rad/s", "m/s")
    assert ap.output_units.get("delta_t", "") == "" and ap.output_units["delta_e"] == "rad"
    assert ap.output_units["phi_c"] == "rad" and ap.output_units["theta_c"] == "rad"


def test_book_a_V1_with_elevator_drag_by_hand():
    # the Aerosonde's C_Ddelta_e is 0; with 0.1 and delta_e = -0.2 the elevator lowers the drag:
    # a_V1 = rho Va S / m (C_D0 + C_Dalpha alpha + C_Ddelta_e delta_e) + rho S_prop C_prop Va / m
    P = dict(rho=1.2, S=0.5, m=10.0, Jx=0.8, Jy=1.1, Jz=1.7, Jxz=0.1, g=9.81, S_prop=0.2,
             C_prop=1.0, k_motor=80.0, C_lp=-0.26, C_np=0.022, C_ldelta_a=0.08, C_ndelta_a=0.06,
             C_Ybeta=-0.98, C_Ydelta_r=-0.17, C_mq=-3.6, C_malpha=-0.38, C_mdelta_e=-0.5,
             C_D0=0.03, C_Dalpha=0.3, C_Ddelta_e=0.1, b_w=2.9, c_w=0.19)
    Va, al, de = 20.0, 0.05, -0.2
    got = fw.tf_coefficients_book(P, Va, al, 0.1, de, 0.4)
    want = 1.2 * 20 * 0.5 / 10 * (0.03 + 0.3 * 0.05 + 0.1 * -0.2) + 1.2 * 0.2 * 1.0 * 20 / 10
    assert got["a_V1"] == pytest.approx(want, rel=1e-14)          # 1.2 * 0.025 + 0.48 = 0.51
    assert want == pytest.approx(0.51)
    with pytest.raises(ParameterError, match="'C_Ddelta_e': is needed by the book"):
        fw.tf_coefficients_book({k: v for k, v in P.items() if k != "C_Ddelta_e"}, Va, al, 0.1,
                                de, 0.4)
    with pytest.raises(ParameterError, match="'b_w': is needed by the book"):
        fw.tf_coefficients_book({k: v for k, v in P.items() if k != "b_w"}, Va, al, 0.1, de, 0.4)


def test_autopilot_throttle_floor_is_zero():
    # far too fast (V_a = 40 m/s for Va_c = 5): δ_t* + k_p_V e_V is far below 0, and the
    # throttle's range is [0, 1] ([BM12] §6.5: no reverse thrust), not [−1, 1]
    des = fw.successive_loop_closure(A, 20.0, **D)
    assert des.gains["k_p_V"] * -35.0 + 0.6 < -1.0
    ap = fw.autopilot(des, trim=TRIM)
    u = dict(chi_c=0.0, h_c=100.0, Va_c=5.0, chi=0.0, phi=0.0, p=0.0, beta=0.0,
             theta=0.05, q=0.0, h=100.0, V_a=40.0)
    y, xd = _outputs(ap, dict(z_chi=0.0, z_beta=0.0, z_h=0.0, z_V=0.0), u)
    assert y["delta_t"] == 0.0
    # just below the floor: δ_t* + k_p_V e_V = −0.05 is held at 0, not passed through
    e = (-0.05 - 0.6) / des.gains["k_p_V"]
    y, _ = _outputs(ap, dict(z_chi=0.0, z_beta=0.0, z_h=0.0, z_V=0.0), dict(u, Va_c=20.0 + e,
                                                                               V_a=20.0))
    assert y["delta_t"] == 0.0
