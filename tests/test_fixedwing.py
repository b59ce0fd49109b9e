"""Chapter-5 coefficients and successive loop closure (gnc_sym.fixedwing).

Independent sources: the Aerosonde figures typed again from shared/reference/aerosonde.md (Table
E.2), Beard & McLain's formulas written out here by hand (ch. 5 and ch. 6, as in
shared/reference/fixed-wing-autopilot.md), the exact a_V1 and a_V2 worked by hand from
V_a' = cos(alpha) u' + sin(alpha) w' (cos a C_X + sin a C_Z = -C_D), and closed-loop poles as
eigenvalues (numpy) of loops composed by name with the engine's interconnect.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import fixedwing as fw
from gnc_sym.errors import ParameterError
from gnc_sym.model import Model, interconnect
from gnc_sym.models.uav import trim, uav_model

# Table E.2 (aerosonde.md), typed here
T = dict(m=13.5, Jx=0.8244, Jy=1.135, Jz=1.759, Jxz=0.1204, S=0.55, b=2.8956, c=0.18994,
         S_prop=0.2027, e=0.9, rho=1.2682, g=9.81, k_motor=80.0, C_prop=1.0, C_L0=0.28,
         C_D0=0.03, C_Lalpha=3.45, C_Dalpha=0.30, C_malpha=-0.38, C_mq=-3.6, C_mdelta_e=-0.5,
         C_Ddelta_e=0.0, C_Dp=0.0437, C_Ybeta=-0.98, C_Ydelta_r=-0.17, C_lp=-0.26, C_np=0.022,
         C_ldelta_a=0.08, C_ndelta_a=0.06)
BOOK = {"C_D0": 0.03, "C_Dalpha": 0.30}   # the linear drag the book's a_V1 uses


def book_by_hand(Va, alpha, theta, de, dt):
    G = T["Jx"] * T["Jz"] - T["Jxz"] ** 2
    G3, G4 = T["Jz"] / G, T["Jxz"] / G
    Cpp = G3 * T["C_lp"] + G4 * T["C_np"]
    Cpda = G3 * T["C_ldelta_a"] + G4 * T["C_ndelta_a"]
    rho, S, b, c, m = T["rho"], T["S"], T["b"], T["c"], T["m"]
    return {
        "a_phi1": -0.5 * rho * Va ** 2 * S * b * Cpp * b / (2 * Va),
        "a_phi2": 0.5 * rho * Va ** 2 * S * b * Cpda,
        "a_theta1": -rho * Va ** 2 * c * S * T["C_mq"] * c / (2 * T["Jy"] * 2 * Va),
        "a_theta2": -rho * Va ** 2 * c * S * T["C_malpha"] / (2 * T["Jy"]),
        "a_theta3": rho * Va ** 2 * c * S * T["C_mdelta_e"] / (2 * T["Jy"]),
        "a_V1": rho * Va * S / m * (T["C_D0"] + T["C_Dalpha"] * alpha + T["C_Ddelta_e"] * de)
        + rho * T["S_prop"] * T["C_prop"] * Va / m,
        "a_V2": rho * T["S_prop"] * T["C_prop"] * T["k_motor"] ** 2 * dt / m,
        "a_V3": T["g"] * math.cos(theta - alpha),
        "a_beta1": -rho * Va * S * T["C_Ybeta"] / (2 * m),
        "a_beta2": rho * Va * S * T["C_Ydelta_r"] / (2 * m),
    }


@pytest.fixture(scope="module")
def at25():
    plant = uav_model()
    tr = trim(25.0, model=plant)
    return plant, tr, fw.transfer_function_coefficients(plant, tr.x, tr.u, book=BOOK)


def test_book_formulas_equal_linearisation_where_exact(at25):
    _plant, tr, res = at25
    hand = book_by_hand(25.0, tr.alpha, tr.theta, tr.delta_e, tr.delta_t)
    for n in ("a_phi1", "a_phi2", "a_theta1", "a_theta2", "a_theta3", "a_V3", "a_beta1",
              "a_beta2"):
        c = res["coefficients"][n]
        assert c["book_is_exact"]
        assert abs(c["linearisation"] - hand[n]) < 1e-9, n
        assert abs(c["book"] - hand[n]) < 1e-9, n
    # magnitudes worked by hand (Gamma3 = 1.2253, Gamma4 = 0.0839 -> C_p_delta_a = 0.1031)
    assert res["coefficients"]["a_phi2"]["linearisation"] == pytest.approx(65.07, abs=0.05)


def test_aV1_aV2_difference_explained_by_hand(at25):
    _plant, tr, res = at25
    Va, al, rho, S, m = 25.0, tr.alpha, T["rho"], T["S"], T["m"]
    AR = T["b"] ** 2 / S
    C_D = T["C_Dp"] + (T["C_L0"] + T["C_Lalpha"] * al) ** 2 / (math.pi * T["e"] * AR)
    kp = rho * T["S_prop"] * T["C_prop"] / m
    aV1 = rho * Va * S / m * C_D + kp * Va * math.cos(al)
    aV2 = kp * T["k_motor"] ** 2 * tr.delta_t * math.cos(al)
    c = res["coefficients"]
    assert abs(c["a_V1"]["linearisation"] - aV1) < 1e-9
    assert abs(c["a_V2"]["linearisation"] - aV2) < 1e-9
    hand = book_by_hand(25.0, tr.alpha, tr.theta, tr.delta_e, tr.delta_t)
    assert abs(c["a_V1"]["book"] - hand["a_V1"]) < 1e-9
    assert not c["a_V1"]["book_is_exact"] and not c["a_V2"]["book_is_exact"]
    ex = res["explained"]
    assert abs(ex["a_V1"]["thrust_along_body_x"] - kp * Va * (math.cos(al) - 1)) < 1e-12
    assert abs(ex["a_V1"]["drag_model"]
               - rho * Va * S / m * (C_D - T["C_D0"] - T["C_Dalpha"] * al)) < 1e-9
    assert abs(ex["a_V1"]["C_D_model"] - C_D) < 1e-9
    assert abs(ex["a_V2"]["ratio"] - math.cos(al)) < 1e-12
    # at Va = 25 m/s the book's linear drag (0.0547) is above the polar's C_D (0.0511), and the
    # thrust along V_a overstates both: the book is ~1 % high on a_V1, 0.34 % on a_V2
    assert c["a_V1"]["difference"] < 0 and c["a_V2"]["difference"] < 0
    assert 0.005 < -c["a_V1"]["difference"] / aV1 < 0.02
    assert -c["a_V2"]["difference"] / aV2 == pytest.approx(1 / math.cos(al) - 1, rel=1e-9)


def test_exact_coefficients_by_finite_differences(at25):
    """a_phi1 and a_V1 again, by central differences of the body-axis model."""
    plant, tr, res = at25
    x0, u0 = np.array(tr.x), np.array(tr.u)
    ip = plant.state_names.index("p")
    d = 1e-6
    xp, xm = x0.copy(), x0.copy()
    xp[ip] += d
    xm[ip] -= d
    fd = (plant.xdot(xp, u0)[ip] - plant.xdot(xm, u0)[ip]) / (2 * d)
    assert -fd == pytest.approx(res["coefficients"]["a_phi1"]["linearisation"], rel=1e-7)

    def Vadot(Va):
        x = x0.copy()
        x[3], x[5] = Va * math.cos(tr.alpha), Va * math.sin(tr.alpha)
        f = plant.xdot(x, u0)
        return (x[3] * f[3] + x[5] * f[5]) / Va
    fd = (Vadot(25 + d) - Vadot(25 - d)) / (2 * d)
    assert -fd == pytest.approx(res["coefficients"]["a_V1"]["linearisation"], rel=1e-6)


def test_not_a_fixed_wing_model_refused():
    m = Model("boat")
    r = m.state("r")
    d = m.input("delta")
    m.set_dynamics(r=d - r)
    with pytest.raises(ParameterError, match="fixed-wing model .* lacks u, v, w"):
        fw.tf_coefficients_exact(m, [0.0], [0.0])


# ---------------------------------------------------------------------------------- ch. 6 gains
def test_gains_equal_book_formulas(at25):
    _plant, _tr, res = at25
    a = {n: v["linearisation"] for n, v in res["coefficients"].items()}
    D = dict(delta_a_max=0.7, e_phi_max=0.3, zeta_phi=0.8, W_chi=7.0, zeta_chi=0.9,
             delta_r_max=0.4, e_beta_max=0.2, zeta_beta=0.75, delta_e_max=0.6, e_theta_max=0.15,
             zeta_theta=0.7, W_h=12.0, zeta_h=0.85, W_V2=9.0, zeta_V2=0.95, omega_n_V=0.8,
             zeta_V=1.1)
    des = fw.successive_loop_closure(a, 25.0, Vg=24.0, g=9.81, **D)
    k = des.gains
    sg = np.sign
    wphi = math.sqrt(abs(a["a_phi2"]) * D["delta_a_max"] / D["e_phi_max"])
    wchi = wphi / D["W_chi"]
    kpb = D["delta_r_max"] / D["e_beta_max"] * sg(a["a_beta2"])
    kpt = D["delta_e_max"] / D["e_theta_max"] * sg(a["a_theta3"])
    wth = math.sqrt(a["a_theta2"] + abs(a["a_theta3"]) * D["delta_e_max"] / D["e_theta_max"])
    KDC = kpt * a["a_theta3"] / (a["a_theta2"] + kpt * a["a_theta3"])
    wh, wv2 = wth / D["W_h"], wth / D["W_V2"]
    want = {
        "k_p_phi": D["delta_a_max"] / D["e_phi_max"] * sg(a["a_phi2"]),
        "k_d_phi": (2 * D["zeta_phi"] * wphi - a["a_phi1"]) / a["a_phi2"],
        "k_p_chi": 2 * D["zeta_chi"] * wchi * 24.0 / 9.81,
        "k_i_chi": wchi ** 2 * 24.0 / 9.81,
        "k_p_beta": kpb,
        "k_i_beta": ((a["a_beta1"] + a["a_beta2"] * kpb) / (2 * D["zeta_beta"])) ** 2
        / a["a_beta2"],
        "k_p_theta": kpt,
        "k_d_theta": (2 * D["zeta_theta"] * wth - a["a_theta1"]) / a["a_theta3"],
        "k_i_h": wh ** 2 / (KDC * 25.0), "k_p_h": 2 * D["zeta_h"] * wh / (KDC * 25.0),
        "k_i_V2": -wv2 ** 2 / (KDC * 9.81),
        "k_p_V2": (a["a_V1"] - 2 * D["zeta_V2"] * wv2) / (KDC * 9.81),
        "k_i_V": D["omega_n_V"] ** 2 / a["a_V2"],
        "k_p_V": (2 * D["zeta_V"] * D["omega_n_V"] - a["a_V1"]) / a["a_V2"],
    }
    assert set(k) == set(want)
    for n, v in want.items():
        assert abs(k[n] - v) < 1e-9, n
    assert abs(des.K_theta_DC - KDC) < 1e-12


def test_bad_design_parameters_refused(at25):
    a = {n: v["linearisation"] for n, v in at25[2]["coefficients"].items()}
    with pytest.raises(ParameterError, match="'e_phi_max': must be > 0"):
        fw.successive_loop_closure(a, 25.0, e_phi_max=-0.1)
    with pytest.raises(ParameterError, match="'zeta_rol': is not a design parameter"):
        fw.successive_loop_closure(a, 25.0, zeta_rol=0.7)


def _tf_plant(a, tr):
    """Beard & McLain's chapter-5 transfer functions as one linear Model, in deviations."""
    m = Model("tf_plant")
    phi, p, chi = m.state("phi"), m.state("p"), m.state("chi")
    beta = m.state("beta")
    theta, q, h = m.state("theta"), m.state("q"), m.state("h")
    V = m.state("V_a")
    de, da, dr, dt = (m.input(n) for n in ("delta_e", "delta_a", "delta_r", "delta_t"))
    m.set_dynamics(phi=p, p=-a["a_phi1"] * p + a["a_phi2"] * da, chi=9.81 / 25.0 * phi,
                   beta=-a["a_beta1"] * beta + a["a_beta2"] * dr,
                   theta=q, q=-a["a_theta1"] * q - a["a_theta2"] * (theta - tr.theta)
                   + a["a_theta3"] * (de - tr.delta_e),
                   h=25.0 * (theta - tr.theta),
                   V_a=-a["a_V1"] * (V - 25.0) + a["a_V2"] * (dt - tr.delta_t))
    return m


# the autopilot's commands come from outside the loop (chi_c is not a typo of the roll loop's
# phi_c: interconnect asks for such near-names to be declared)
COMMANDS = ["chi_c", "h_c", "Va_c"]

@pytest.fixture(scope="module")
def tf_loop(at25):
    _plant, tr, res = at25
    a = {n: v["linearisation"] for n, v in res["coefficients"].items()}
    des = fw.successive_loop_closure(a, 25.0)
    ap = fw.autopilot(des, trim={"theta": tr.theta, "delta_e": tr.delta_e,
                                 "delta_t": tr.delta_t})
    loop = interconnect([_tf_plant(a, tr), ap], name="tf_loop", external=COMMANDS)
    x0 = {n: 0.0 for n in loop.state_names}
    x0.update(theta=tr.theta, h=100.0, V_a=25.0)
    u0 = {"chi_c": 0.0, "h_c": 100.0, "Va_c": 25.0}
    return des, loop.linearise(x0, u0)


@pytest.mark.parametrize("loop, states", [("roll", ["phi", "p"]), ("pitch", ["theta", "q"]),
                                          ("sideslip", ["beta", "z_beta"]),
                                          ("airspeed_throttle", ["V_a", "z_V"])])
def test_inner_loop_poles_where_the_design_put_them(tf_loop, loop, states):
    des, lin = tf_loop
    got = np.sort_complex(np.linalg.eigvals(lin.subsystem(states).A))
    want = np.sort_complex(np.array(des.poles[loop]))
    assert np.allclose(got, want, atol=1e-9), (got, want)
    # and the poles are those of s^2 + 2 zeta w_n s + w_n^2 for the loops with a named zeta
    zeta = {"roll": "zeta_phi", "pitch": "zeta_theta", "sideslip": "zeta_beta",
            "airspeed_throttle": "zeta_V"}[loop]
    wn = abs(want[0])
    assert -want[0].real / wn == pytest.approx(des.params[zeta], rel=1e-9) or \
        des.params[zeta] >= 1


def _outer_error(at25, W):
    """Relative error of the two slow closed-loop poles' polynomial (s^2 + a1 s + a0) against the
    course and altitude designs, for bandwidth separation W."""
    _plant, tr, res = at25
    a = {n: v["linearisation"] for n, v in res["coefficients"].items()}
    des = fw.successive_loop_closure(a, 25.0, W_chi=W, W_h=W, zeta_chi=0.707, zeta_h=0.707)
    ap = fw.autopilot(des, trim={"theta": tr.theta, "delta_e": tr.delta_e,
                                 "delta_t": tr.delta_t})
    loop = interconnect([_tf_plant(a, tr), ap], external=COMMANDS)
    x0 = {n: 0.0 for n in loop.state_names}
    x0.update(theta=tr.theta, h=100.0, V_a=25.0)
    lin = loop.linearise(x0, {"chi_c": 0.0, "h_c": 100.0, "Va_c": 25.0})
    err = {}
    for name, states in (("course", ["phi", "p", "chi", "z_chi"]),
                         ("altitude", ["theta", "q", "h", "z_h"])):
        ev = np.linalg.eigvals(lin.subsystem(states).A)
        assert np.all(ev.real < 0)
        slow = ev[np.argsort(np.abs(ev))[:2]]
        got, want = np.poly(slow).real, np.poly(des.poles[name]).real
        err[name] = np.max(np.abs(got[1:] / want[1:] - 1))
    return err


def test_outer_loop_poles_tend_to_design_as_W_grows(at25):
    """The outer loops are designed as if the inner loop were instantaneous: their poles are those
    of the design up to O(1/W) (W the bandwidth separation), so doubling W halves the error."""
    e30, e60 = _outer_error(at25, 30.0), _outer_error(at25, 60.0)
    for name in ("course", "altitude"):
        assert e60[name] < 0.05
        assert 0.4 < e60[name] / e30[name] < 0.6, (e30, e60)


# ---------------------------------------------------------------------------------- CLI
def test_cli_linearise_transfer_functions(capsys):
    import json

    from gnc_sym.cli import main

    rc = main(["linearise", "aerosonde", "--trim", "--set", "Va=25", "--transfer-functions",
               "--json"])
    out = json.loads(capsys.readouterr().out)["linearise"]
    assert rc == 0
    tf = out["transfer_functions"]
    tr = trim(25.0)
    hand = book_by_hand(25.0, tr.alpha, tr.theta, tr.delta_e, tr.delta_t)
    for n in fw.EXACT_IN_BOOK:
        assert abs(tf["coefficients"][n]["linearisation"] - hand[n]) < 1e-9, n
    assert abs(tf["coefficients"]["a_V1"]["book"] - hand["a_V1"]) < 1e-9
    assert tf["trim"]["Va"] == pytest.approx(25.0, abs=1e-12)
    assert "a_phi2 / (s (s + a_phi1))" == tf["transfer_functions"]["phi/delta_a"]
    # the --set parameters reach the coefficients (a_beta1 is proportional to 1/m)
    main(["linearise", "aerosonde", "--trim", "--set", "Va=25", "--set", "m=27",
          "--transfer-functions", "--json"])
    tf2 = json.loads(capsys.readouterr().out)["linearise"]["transfer_functions"]
    assert tf2["coefficients"]["a_beta1"]["linearisation"] == pytest.approx(
        hand["a_beta1"] / 2, rel=1e-9)


def test_cli_transfer_functions_of_a_ship_refused(capsys):
    from gnc_sym.cli import main

    rc = main(["linearise", "nomoto", "--trim", "--transfer-functions"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err
    assert "'transfer-functions': must be a fixed-wing model" in err


# ---------------------------------------------------------------------------------- wind inputs
def test_uav_in_a_steady_wind_is_the_trim_carried_by_the_air_mass():
    """Galilean invariance: ground velocity = trim air velocity + wind keeps every rate of the trim;
    the position moves with the wind; zero wind is the wind-free model."""
    tr = trim(25.0)
    plant, windy = uav_model(), uav_model(wind=True)
    w_ned = np.array([1.5, 5.0, 0.0])
    th = tr.theta
    Rt = np.array([[math.cos(th), 0, -math.sin(th)], [0, 1, 0], [math.sin(th), 0, math.cos(th)]])
    x = np.array(tr.x, dtype=float)
    x[3:6] += Rt @ w_ned                       # body components of the wind (psi = phi = 0)
    u = dict(zip(plant.input_names, tr.u), wind_n=w_ned[0], wind_e=w_ned[1], wind_d=0.0,
             u_wg=0.0, v_wg=0.0, w_wg=0.0)
    xd = windy.xdot(x, u)
    assert np.max(np.abs(xd[3:])) < 1e-10
    assert xd[0] == pytest.approx(25.0 + 1.5) and xd[1] == pytest.approx(5.0)
    y = dict(zip(windy.output_names, np.array(windy.h(x, windy.input_vector(u),
                                                      windy.param_values())).ravel()))
    assert y["V_a"] == pytest.approx(25.0) and abs(y["beta"]) < 1e-12
    assert y["chi"] == pytest.approx(math.atan2(5.0, 26.5))
    calm = dict(u, wind_n=0.0, wind_e=0.0)
    assert np.allclose(windy.xdot(tr.x, calm), plant.xdot(tr.x, tr.u), atol=0, rtol=0)


# ---------------------------------------------------------------------------------- anti-windup
def test_pi_antiwindup_freezes_only_while_pushing_into_the_limit():
    from gnc_sym.control import pi_antiwindup

    # unsaturated: u = ff + kp e + ki z, z' = e
    assert pi_antiwindup(0.1, 0.2, 2.0, 1.0, -1.0, 1.0, ff=0.05) == (pytest.approx(0.45), 0.1)
    # saturated high with e > 0 (ki > 0): frozen; with e < 0: integrates (unwinds)
    assert pi_antiwindup(1.0, 0.0, 2.0, 1.0, -1.0, 1.0) == (1.0, 0.0)
    assert pi_antiwindup(-0.1, 5.0, 2.0, 1.0, -1.0, 1.0) == (1.0, -0.1)
    # a negative integral gain reverses the test (k_i e < 0 pushes the output down)
    assert pi_antiwindup(1.0, 0.0, -2.0, -1.0, -1.0, 1.0) == (-1.0, 0.0)
    # the CasADi form equals the numeric one on a grid
    e, z = ca.SX.sym("e"), ca.SX.sym("z")
    u, zd = pi_antiwindup(e, z, 2.0, -0.5, -0.3, 0.4, ff=0.1, d=0.05)
    f = ca.Function("pi", [e, z], [u, zd])
    for ev in np.linspace(-1, 1, 9):
        for zv in np.linspace(-2, 2, 9):
            un, zn = pi_antiwindup(float(ev), float(zv), 2.0, -0.5, -0.3, 0.4, ff=0.1, d=0.05)
            uc, zc = (float(v) for v in f(ev, zv))
            assert (uc, zc) == (pytest.approx(un, abs=1e-15), pytest.approx(zn, abs=1e-15))


def test_full_model_closed_loop_is_stable_at_the_trim_with_the_inner_poles_near_design(at25):
    """The autopilot on the full 12-state model (yaw damper), linearised at the trim: stable; the
    pitch mode within 10 % of where the design on the transfer functions put it; the roll mode's
    decay rate within 10 % but its frequency lower (-9.2 +- 3.6j against -9.9 +- 9.9j): the full
    model's p' also depends on beta and r (C_p_beta, C_p_r), which a_phi2 / (s (s + a_phi1))
    leaves out."""
    plant, tr, res = at25
    a = {n: v["linearisation"] for n, v in res["coefficients"].items()}
    des = fw.successive_loop_closure(a, 25.0)
    ap = fw.autopilot(des, trim={"theta": tr.theta, "delta_e": tr.delta_e,
                                 "delta_t": tr.delta_t}, yaw="damper")
    windy = uav_model(wind=True)
    loop = interconnect([windy, ap], name="full_loop", external=COMMANDS)
    x0 = {n: 0.0 for n in loop.state_names}
    x0.update(dict(zip(plant.state_names, tr.x)))
    u0 = {n: 0.0 for n in loop.input_names}
    u0.update(chi_c=0.0, h_c=float(tr.x[2]), Va_c=25.0)
    ev = np.linalg.eigvals(loop.linearise(x0, u0).A)
    keep = np.abs(ev) > 1e-8           # p_n, p_e (and psi) are integrators of the others
    assert np.all(ev[keep].real < 0)
    for w in des.poles["pitch"]:
        assert np.min(np.abs(ev - w)) < 0.10 * abs(w), (w, np.sort_complex(ev))
    w = des.poles["roll"][0]
    roll = ev[np.argmin(np.abs(ev.real - w.real) + 10 * (np.abs(ev.imag) < 1))]
    assert abs(roll.real - w.real) < 0.10 * abs(w.real) and 1 < abs(roll.imag) < abs(w.imag)
