"""Ship models against hand-derived values (Fossen 2021 Ch. 7 Nomoto, Ch. 12 LOS, Ch. 2 kinematics)."""
import math

import numpy as np
import pytest

from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.models import ship


def test_nomoto_rate_and_steady_state():
    m = ship.nomoto()
    assert m.state_names == ["r"] and m.input_names == ["delta"] and m.param_names == ["T", "K"]
    # (K δ - r)/T by hand
    assert m.xdot([0.02], [0.1], {"T": 10.0, "K": 0.5}) == pytest.approx([(0.5 * 0.1 - 0.02) / 10])
    # steady state r = K δ
    assert m.steady_state([math.radians(10)])[0] == pytest.approx(0.1 * math.radians(10))


def test_nomoto_domains():
    m = ship.nomoto()
    with pytest.raises(ParameterError, match="'T'"):
        m.param_values({"T": 0})
    with pytest.raises(ParameterError, match="'K'"):
        m.param_values({"K": 0})
    with pytest.raises(ParameterError, match="'U'"):
        ship.path_following().param_values({"U": -1})


def test_nomoto_disturbance_and_saturation():
    m = ship.nomoto(disturbance=True, saturation=True)
    assert m.param_names == ["T", "K", "d", "delta_max"]
    # δ = 1 rad saturates at 35 deg; d = 0.01 adds to it
    got = m.xdot([0.0], [1.0], {"d": 0.01})[0]
    assert got == pytest.approx(0.1 * (math.radians(35) + 0.01) / 22)
    assert ship.rudder_saturation(-2.0) == pytest.approx(-math.radians(35))
    assert ship.rudder_saturation(0.1) == pytest.approx(0.1)


def test_nomoto_pd_gains_by_hand():
    # T ψ̈ + (1 + K Kd) ψ̇ + K Kp ψ = 0 against s² + 2ζω_n s + ω_n²: Kp = T ω_n²/K, Kd = (2ζω_nT − 1)/K
    Kp, Kd = ship.nomoto_pd_gains(22.0, 0.1, 1.0, 0.1)
    assert (Kp, Kd) == pytest.approx((2.2, 34.0), rel=1e-12)
    assert np.roots([22.0, 1 + 0.1 * Kd, 0.1 * Kp]) == pytest.approx([-0.1, -0.1], abs=1e-6)
    # a negative K flips both gains; K Kd and K Kp keep their signs
    assert ship.nomoto_pd_gains(22.0, -0.1, 1.0, 0.1) == pytest.approx((-2.2, -34.0), rel=1e-12)
    with pytest.raises(DesignError, match="zeta"):
        ship.nomoto_pd_gains(22.0, 0.1, 0.1, 0.1)  # 2ζω_nT = 0.44 < 1: K_d < 0


def test_path_following_composes_nomoto():
    m = ship.path_following()
    assert m.state_names == ["N", "E", "psi", "r"] and m.param_names == ["T", "K", "U"]
    psi, r, d = 0.7, 0.01, 0.05
    got = m.xdot([1.0, 2.0, psi, r], [d], {"U": 5.0})
    assert got == pytest.approx([5 * math.cos(psi), 5 * math.sin(psi), r, (0.1 * d - r) / 22])


def test_cross_track_matches_path_frame_derivative():
    # y_e = -(N-Nk) sin χp + (E-Ek) cos χp  =>  ẏ_e = -Ṅ sin χp + Ė cos χp
    m = ship.cross_track()
    U, psi, chi = 3.0, 2.5, -2.0
    yd = m.xdot([0.0, psi, 0.0], [0.0], {"U": U, "chi_p": chi})[0]
    assert yd == pytest.approx(-U * math.cos(psi) * math.sin(chi) + U * math.sin(psi) * math.cos(chi))
    lin = m.linearise(p={"U": 10.0})
    assert np.allclose(lin.A, [[0, 10, 0], [0, 0, 1], [0, 0, -1 / 22]])
    assert np.allclose(lin.B.ravel(), [0, 0, 0.1 / 22])


def test_kinematics_6dof_rows():
    m = ship.kinematics_6dof()
    phi, th, psi = 0.1, -0.2, 0.3
    u, v, w, p, q, r = 1.0, 0.5, -0.3, 0.01, 0.02, 0.03
    x = m.xdot([0, 0, 0, phi, th, psi], [u, v, w, p, q, r])
    s, c = math.sin, math.cos
    E_dot = (u * s(psi) * c(th) + v * (c(psi) * c(phi) + s(phi) * s(th) * s(psi))
             + w * (s(th) * s(psi) * c(phi) - c(psi) * s(phi)))     # ERRATA 1
    psi_dot = q * s(phi) / c(th) + r * c(phi) / c(th)
    assert x[1] == pytest.approx(E_dot) and x[5] == pytest.approx(psi_dot)


def test_turning_radius():
    assert ship.turning_radius(10, 0.1, math.radians(10)) == pytest.approx(1800 / math.pi)
