"""models/ship.py against values worked by hand and numpy equations typed here (issue 24).

Written to kill the mutants the module's own tests let through: the parameter defaults and their
domains, the options' order, the PD-gain refusal at its exact boundary, the rudder limit, the
full 6-DOF kinematics (every row, typed here from Fossen 2021 eq. 2.18/2.29 with ERRATA 1), the
PD autopilot across the ±π cut and the composed heading loop's characteristic polynomial.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.models import ship


def _h(m, x, u, params=None):
    """The outputs of ``m`` at (x, u) with the default parameters (overridden by ``params``)."""
    return np.array(m.h(m.state_vector(x), m.input_vector(u), m.param_values(params))).ravel()


def _var(m, name):
    return next(v for v in m.params if v.name == name)


def test_delta_max_is_35_degrees():
    assert ship.DELTA_MAX == pytest.approx(35 * math.pi / 180, rel=1e-15)


def test_defaults_units_and_domains_of_every_model():
    assert ship.nomoto().defaults() == {"T": 22.0, "K": 0.1}
    full = ship.nomoto(disturbance=True, saturation=True)
    assert full.defaults() == pytest.approx({"T": 22.0, "K": 0.1, "d": 0.0,
                                             "delta_max": 35 * math.pi / 180})
    assert [(v.name, v.domain) for v in full.params] == [
        ("T", "positive"), ("K", "nonzero"), ("d", "real"), ("delta_max", "positive")]
    assert ship.nomoto(disturbance=True).param_names == ["T", "K", "d"]
    assert ship.nomoto(saturation=True).param_names == ["T", "K", "delta_max"]
    pf = ship.path_following(disturbance=True, saturation=True)
    assert pf.param_names == ["T", "K", "d", "delta_max", "U"]
    assert pf.defaults()["U"] == 10.0 and _var(pf, "U").domain == "positive"
    ct = ship.cross_track()
    assert ct.param_names == ["T", "K", "U", "chi_p"]
    assert ct.defaults() == {"T": 22.0, "K": 0.1, "U": 10.0, "chi_p": 0.0}
    with pytest.raises(ParameterError, match="'delta_max'"):
        full.param_values({"delta_max": 0.0})
    ap = ship.pd_autopilot()
    assert ap.param_names == ["Kp", "Kd", "delta_max"]
    assert ap.defaults() == pytest.approx({"Kp": 1.0, "Kd": 0.0, "delta_max": 35 * math.pi / 180})
    assert ship.pd_autopilot(saturation=False).param_names == ["Kp", "Kd"]
    assert ship.nomoto_yaw().param_names == ["T", "K"]
    assert ship.heading_loop().param_names == ["T", "K", "Kp", "Kd"]
    assert ship.heading_loop(saturation=True, disturbance=True).param_names == [
        "T", "K", "d", "Kp", "Kd", "delta_max"]


def test_rudder_saturation_numbers_arrays_casadi_and_a_custom_limit():
    lim = 35 * math.pi / 180
    assert ship.rudder_saturation(lim - 1e-9) == pytest.approx(lim - 1e-9, rel=1e-15)
    assert ship.rudder_saturation(0.3, 0.2) == pytest.approx(0.2)
    assert ship.rudder_saturation(-0.3, 0.2) == pytest.approx(-0.2)
    a = ship.rudder_saturation(np.array([-1.0, -0.1, 0.0, 0.1, 1.0]))
    assert a == pytest.approx(np.clip([-1.0, -0.1, 0.0, 0.1, 1.0], -lim, lim))
    d = ca.SX.sym("d")
    f = ca.Function("f", [d], [ship.rudder_saturation(d)])
    assert [float(f(v)) for v in (-2.0, 0.25, 2.0)] == pytest.approx([-lim, 0.25, lim])


def test_turning_radius_is_positive_for_either_sign():
    # R = U / |K δ| = 5 / (0.05 * 0.2) = 500 m
    assert ship.turning_radius(5.0, 0.05, 0.2) == pytest.approx(500.0)
    assert ship.turning_radius(5.0, -0.05, 0.2) == pytest.approx(500.0)
    assert ship.turning_radius(5.0, 0.05, -0.2) == pytest.approx(500.0)


def test_pd_gains_other_values_by_hand():
    # T = 10, K = 0.5, ζ = 0.8, ω_n = 0.3: Kp = 10·0.09/0.5 = 1.8, Kd = (4.8 − 1)/0.5 = 7.6
    assert ship.nomoto_pd_gains(10.0, 0.5, 0.8, 0.3) == pytest.approx((1.8, 7.6), rel=1e-12)


def test_pd_gains_at_the_boundary_kd_zero_is_accepted():
    # 2 ζ ω_n T = 2·0.5·0.25·4 = 1 exactly (binary fractions): K_d = 0 is allowed (K K_d = 0)
    Kp, Kd = ship.nomoto_pd_gains(4.0, 0.5, 0.5, 0.25)
    assert Kd == 0.0 and Kp == pytest.approx(4 * 0.0625 / 0.5)


def test_pd_gains_refuse_kp_of_the_wrong_sign_and_name_the_numbers():
    # T = -4, ζ = -0.5, ω_n = 0.5, K = 1: K_d = (2 - 1)/1 = 1 > 0 but K_p = -4·0.25 = -1 < 0
    with pytest.raises(DesignError, match="zeta"):
        ship.nomoto_pd_gains(-4.0, 1.0, -0.5, 0.5)
    # T = -1, ζ = -1, ω_n = 0.5, K = 1: K_d = (1 - 1)/1 = 0 (allowed), K_p = -0.25 in (-1, 0)
    with pytest.raises(DesignError, match="zeta"):
        ship.nomoto_pd_gains(-1.0, 1.0, -1.0, 0.5)
    # ω_n = 0: K_p = 0 (K K_p <= 0) and K_d = -1/K
    with pytest.raises(DesignError):
        ship.nomoto_pd_gains(22.0, 0.1, 1.0, 0.0)
    # the exam's ζ = 0.1: 2·0.1·0.1·22 = 0.44, K_d = (0.44 − 1)/0.1 = −5.6
    with pytest.raises(DesignError) as e:
        ship.nomoto_pd_gains(22.0, 0.1, 0.1, 0.1)
    assert "Kd = -5.6" in str(e.value) and "= 0.44 < 1" in str(e.value)
    assert "zeta = 0.1 " in str(e.value)


@pytest.mark.parametrize("kind", [ca.SX, ca.MX])
def test_pd_gains_of_casadi_symbols_are_unchecked_expressions(kind):
    T, K, z, w = (kind.sym(n) for n in ("T", "K", "z", "w"))
    Kp, Kd = ship.nomoto_pd_gains(T, K, z, w)
    f = ca.Function("g", [T, K, z, w], [Kp, Kd])
    # the refused numeric case (ζ = 0.1) comes back as numbers: Kp = 2.2, Kd = −5.6
    kp, kd = (float(v) for v in f(22.0, 0.1, 0.1, 0.1))
    assert (kp, kd) == pytest.approx((2.2, -5.6), rel=1e-12)
    # and only one symbol is enough to skip the check
    Kp1, Kd1 = ship.nomoto_pd_gains(22.0, 0.1, 0.1, w)
    g = ca.Function("g1", [w], [Kd1])
    assert float(g(0.1)) == pytest.approx(-5.6)


def test_nomoto_disturbance_without_saturation_and_a_custom_limit():
    m = ship.nomoto(disturbance=True)
    # (K (δ + d) − r)/T with δ = 1 rad (not limited), d = 0.02, r = 0.01
    got = m.xdot([0.01], [1.0], {"T": 10.0, "K": 0.5, "d": 0.02})[0]
    assert got == pytest.approx((0.5 * 1.02 - 0.01) / 10)
    s = ship.nomoto(saturation=True)
    assert s.xdot([0.0], [-1.0], {"delta_max": 0.2})[0] == pytest.approx(0.1 * -0.2 / 22)
    assert s.xdot([0.0], [0.1], {"delta_max": 0.2})[0] == pytest.approx(0.1 * 0.1 / 22)


def test_path_following_passes_disturbance_and_limit_to_the_yaw_rate():
    m = ship.path_following(disturbance=True, saturation=True)
    p = {"T": 10.0, "K": 0.5, "d": 0.01, "delta_max": 0.2, "U": 4.0}
    x = m.xdot([0.0, 0.0, -0.4, 0.03], [0.9], p)
    assert x == pytest.approx([4 * math.cos(-0.4), 4 * math.sin(-0.4), 0.03,
                               (0.5 * (0.2 + 0.01) - 0.03) / 10])


def test_cross_track_with_disturbance_and_path_angle():
    m = ship.cross_track(disturbance=True)
    p = {"T": 5.0, "K": 0.2, "d": 0.05, "U": 2.0, "chi_p": 0.3}
    x = m.xdot([1.0, 0.1, 0.02], [0.1], p)
    assert x == pytest.approx([2 * math.sin(0.1 - 0.3), 0.02, (0.2 * 0.15 - 0.02) / 5])


def _J_numpy(phi, th, psi):
    """J_Θ = diag(R_zyx, T_Θ), Fossen 2021 eq. 2.18 and 2.29, typed here."""
    c, s = np.cos, np.sin
    R = np.array([
        [c(psi) * c(th), -s(psi) * c(phi) + c(psi) * s(th) * s(phi),
         s(psi) * s(phi) + c(psi) * c(phi) * s(th)],
        [s(psi) * c(th), c(psi) * c(phi) + s(phi) * s(th) * s(psi),
         -c(psi) * s(phi) + s(th) * s(psi) * c(phi)],
        [-s(th), c(th) * s(phi), c(th) * c(phi)]])
    T = np.array([[1, s(phi) * np.tan(th), c(phi) * np.tan(th)],
                  [0, c(phi), -s(phi)],
                  [0, s(phi) / c(th), c(phi) / c(th)]])
    Jm = np.zeros((6, 6))
    Jm[:3, :3], Jm[3:, 3:] = R, T
    return Jm


def test_kinematics_6dof_every_row_against_numpy():
    m = ship.kinematics_6dof()
    assert m.state_names == ["N", "E", "D", "phi", "theta", "psi"]
    assert m.input_names == ["u", "v", "w", "p", "q", "r"] and m.param_names == []
    assert [v.unit for v in m.inputs] == ["m/s"] * 3 + ["rad/s"] * 3
    assert [v.unit for v in m.states] == ["m"] * 3 + ["rad"] * 3
    rng = np.random.default_rng(3)
    for _ in range(5):
        att = rng.uniform(-1.2, 1.2, 3)
        nu = rng.normal(size=6)
        x = m.xdot([5.0, -2.0, 1.0, *att], list(nu))
        assert x == pytest.approx(_J_numpy(*att) @ nu, rel=1e-12, abs=1e-12)


def test_pd_autopilot_output_across_the_pi_cut_and_saturated():
    m = ship.pd_autopilot(Kp=2.0, Kd=3.0)
    assert m.output_names == ["delta"] and m.input_names == ["psi", "r", "psi_d"]
    # ψ − ψ_d = 6 rad -> ssa = 6 − 2π = −0.28319; δ = −2·(−0.28319) − 3·0.01 = 0.53637 > limit?
    e = 6.0 - 2 * math.pi
    lim = 35 * math.pi / 180
    want = -2.0 * e - 3.0 * 0.01
    assert _h(m, [], [3.0, 0.01, -3.0]) == pytest.approx([min(want, lim)])
    # small error: not limited
    assert _h(m, [], [0.1, 0.02, 0.05]) == pytest.approx([-2.0 * 0.05 - 3.0 * 0.02])
    # large error: limited at −δ_max on the other side
    assert _h(m, [], [1.0, 0.0, 0.0]) == pytest.approx([-lim])
    free = ship.pd_autopilot(Kp=2.0, Kd=3.0, saturation=False)
    assert _h(free, [], [1.0, 0.0, 0.0]) == pytest.approx([-2.0])


def test_pd_autopilot_names_its_output_and_limit():
    m = ship.pd_autopilot(output="delta_c", limit="dc_max", limit_default=0.1)
    assert m.output_names == ["delta_c"] and m.param_names == ["Kp", "Kd", "dc_max"]
    assert m.defaults()["dc_max"] == 0.1
    assert _h(m, [], [1.0, 0.0, 0.0]) == pytest.approx([-0.1])


def test_heading_loop_characteristic_polynomial_by_hand():
    # T ψ̈ + (1 + K Kd) ψ̇ + K Kp ψ = K Kp ψ_d: with T = 10, K = 0.5, Kp = 0.8, Kd = 4
    # 10 s² + 3 s + 0.4 -> poles of s² + 0.3 s + 0.04: −0.15 ± j 0.1323
    m = ship.heading_loop()
    assert m.state_names == ["psi", "r"] and m.input_names == ["psi_d"]
    lin = m.linearise(params={"T": 10.0, "K": 0.5, "Kp": 0.8, "Kd": 4.0})
    assert np.allclose(lin.A, [[0, 1], [-0.04, -0.3]])
    assert np.allclose(lin.B.ravel(), [0, 0.04])
    assert sorted(np.linalg.eigvals(lin.A), key=lambda z: z.imag) == pytest.approx(
        sorted(np.roots([10, 3, 0.4]), key=lambda z: z.imag))


def test_heading_loop_disturbance_shifts_the_yaw_acceleration():
    m = ship.heading_loop(disturbance=True)
    p = {"T": 10.0, "K": 0.5, "Kp": 0.8, "Kd": 4.0, "d": 0.01}
    # at ψ = ψ_d, r = 0: δ = 0, ṙ = K d / T = 0.0005
    x = m.xdot([0.2, 0.0], [0.2], p)
    assert x == pytest.approx([0.0, 0.5 * 0.01 / 10])


def test_nomoto_yaw_dynamics():
    m = ship.nomoto_yaw(disturbance=True, saturation=True)
    assert m.state_names == ["psi", "r"] and m.param_names == ["T", "K", "d", "delta_max"]
    x = m.xdot([0.3, 0.02], [-2.0], {"d": 0.01})
    lim = 35 * math.pi / 180
    assert x == pytest.approx([0.02, (0.1 * (-lim + 0.01) - 0.02) / 22])


def test_pd_gains_refuse_a_negative_gain_ship_needing_kd_of_the_other_sign():
    # K = −0.1 (a ship turning the other way), ζ = 0.1: K_d = (0.44 − 1)/(−0.1) = +5.6 > 0 but
    # K K_d = −0.56 < 0 (the rule is on the product, not on K_d's sign)
    with pytest.raises(DesignError, match="zeta") as e:
        ship.nomoto_pd_gains(22.0, -0.1, 0.1, 0.1)
    assert "Kd = 5.6" in str(e.value)
    # and K = −0.1 with ζ = 1 is accepted: K_p = −2.2, K_d = −34 (both products positive)
    assert ship.nomoto_pd_gains(22.0, -0.1, 1.0, 0.1) == pytest.approx((-2.2, -34.0), rel=1e-12)


def test_pd_gains_rule_is_on_the_product_at_any_magnitude_of_k():
    # K K_p = T ω_n² > 0 for every K != 0 of the domain: K = 1e-170, T = ζ = ω_n = 1 gives
    # K_p = 1/K = 1e170 and K_d = (2 − 1)/K = 1e170, accepted (a quotient K/K_p = K² would
    # underflow to 0 there and refuse them)
    Kp, Kd = ship.nomoto_pd_gains(1.0, 1e-170, 1.0, 1.0)
    assert (Kp, Kd) == pytest.approx((1e170, 1e170), rel=1e-12)


def test_pd_gains_refuse_a_proportional_gain_of_zero_even_with_kd_positive():
    # the documented rule K K_p <= 0 at K_p = 0 where K K_d > 0: T = K = 1, ω_n = 1e-200 (ω_n²
    # underflows, K_p = T ω_n²/K = 0: no heading feedback), ζ = 1e200 (2 ζ ω_n T = 2, K_d = 1)
    with pytest.raises(DesignError, match="zeta"):
        ship.nomoto_pd_gains(1.0, 1.0, 1e200, 1e-200)
