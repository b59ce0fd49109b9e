"""models/navigation.py against numpy and finite differences (issue 24 mutation tests).

The vehicle's state equations and both measurements with noise and bias, the INS with another
gravity, REMUS 100 at another speed, the refusals of check_M_D at their thresholds, and the
manoeuvre's attitude, rates (finite differences of Θ(t) through T(Θ)) and force, typed here from
the docstrings' formulas (exam Problem 3, [F21] eq. 2.29, [P01]).
"""
import math

import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.models import navigation as nav
from test_navigation import R_np, S_np      # elementary rotations, numpy cross product


def T_np(phi, th):
    c, s, t = np.cos, np.sin, np.tan
    return np.array([[1, s(phi) * t(th), c(phi) * t(th)], [0, c(phi), -s(phi)],
                     [0, s(phi) / c(th), c(phi) / c(th)]])


def test_remus100_default_and_other_speed_and_refusal():
    M0, D0 = nav.remus100_MD()
    np.testing.assert_allclose(np.diag(D0), [1.62 * 1.5, 28.6 * 1.5, 28.6 * 1.5], rtol=1e-14)
    M, D = nav.remus100_MD(2.0)
    m = 299.0 / 9.81
    np.testing.assert_allclose(M, np.diag([m + 0.930, m + 35.5, m + 35.5]), rtol=1e-14)
    np.testing.assert_allclose(D, np.diag([3.24, 57.2, 57.2]), rtol=1e-14)
    assert not (M - np.diag(np.diag(M))).any() and not (D - np.diag(np.diag(D))).any()
    for bad in (0.0, -1.0):
        with pytest.raises(ParameterError, match="u0"):
            nav.remus100_MD(bad)


def test_check_M_D_thresholds_and_messages():
    # nonsingular relative to its own scale: accepted however small
    M, D = nav.check_M_D(1e-20 * np.eye(3), np.zeros((3, 3)))
    assert M[0, 0] == 1e-20 and M.dtype == float
    # well conditioned but with a singular value below one: accepted
    nav.check_M_D(np.diag([1.0, 1.0, 0.5]), np.eye(3))
    # singular: refused naming M
    with pytest.raises(ParameterError) as e:
        nav.check_M_D(np.diag([1.0, 1.0, 1e-13]), np.eye(3))
    assert e.value.name == "M" and "nonsingular" in str(e.value)
    for A, name in ((np.full((3, 3), np.nan), "M"), ([[1, 0, 0], [0, 1, 0], [0, 0, np.inf]], "D")):
        args = (A, np.eye(3)) if name == "M" else (np.eye(3), A)
        with pytest.raises(ParameterError, match="finite") as e:
            nav.check_M_D(*args)
        assert e.value.name == name
    with pytest.raises(ParameterError, match="numbers") as e:
        nav.check_M_D(np.eye(3), [["a", "b", "c"]] * 3)
    assert e.value.name == "D"


def test_vehicle_needs_both_matrices_or_neither():
    for M, D, name in ((np.eye(3), None, "D"), (None, np.eye(3), "M")):
        with pytest.raises(ParameterError, match="both") as e:
            nav.vehicle(M, D)
        assert e.value.name == name
    m = nav.vehicle()
    M, D = nav.remus100_MD()
    np.testing.assert_array_equal(m.M, M)
    np.testing.assert_array_equal(m.D, D)
    assert m.name == "vehicle" and nav.vehicle(bias=True).name == "vehicle_bias"
    assert nav.vehicle(name="auv").name == "auv"


@pytest.mark.parametrize("bias", [False, True])
def test_vehicle_states_and_measurements_against_numpy(bias):
    rng = np.random.default_rng(21)
    M = np.diag([40.0, 70.0, 75.0]) + 2.0 * np.ones((3, 3))
    D = np.array([[5.0, 0.5, 0.0], [0.3, 40.0, 1.0], [0.0, 2.0, 45.0]])
    m = nav.vehicle(M, D, bias=bias)
    names = (nav.POSITION + nav.VELOCITY_B + (nav.BIAS if bias else []))
    assert m.state_names == names
    assert m.input_names == (nav.TAU + nav.GRAVITY + nav.PROCESS_NOISE
                             + (nav.BIAS_NOISE if bias else []) + nav.GNSS_NOISE + nav.ACC_NOISE)
    assert m.param_names == nav.ATTITUDE + nav.RATES
    assert m.output_names == nav.Z1 + nav.Z2
    assert m.defaults() == dict.fromkeys(nav.ATTITUDE + nav.RATES, 0.0)
    for _ in range(5):
        p, v, b = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        tau, g, v1, v2 = (rng.normal(size=3) for _ in range(4))
        w1, w2 = rng.normal(size=3), rng.normal(size=3)
        Th, w = rng.uniform(-1.2, 1.2, 3), rng.uniform(-1, 1, 3)
        x = np.concatenate([p, v] + ([b] if bias else []))
        u = np.concatenate([tau, g, v1] + ([v2] if bias else []) + [w1, w2])
        par = np.concatenate([Th, w])
        R = R_np(*Th)
        vdot = np.linalg.solve(M, tau - D @ v) + v1
        want = np.concatenate([R @ v, vdot] + ([v2] if bias else []))
        np.testing.assert_allclose(m.xdot(x, u, par), want, rtol=1e-12, atol=1e-12)
        y = np.array(m.h(x, u, par)).ravel()
        # (32): z2 = v̇ᵇ + S(ω) vᵇ − Rᵀ gⁿ (+ b) + w2
        z2 = vdot + S_np(w) @ v - R.T @ g + (b if bias else 0) + w2
        np.testing.assert_allclose(y, np.concatenate([p + w1, z2]), rtol=1e-11, atol=1e-11)


def test_specific_force_by_hand_at_a_pure_rotation():
    import casadi as ca
    # Θ = 0, ω = [0, 0, r], vᵇ = [U, 0, 0], v̇ᵇ = 0: f = S(ω) v − g = [0, r U, −g]
    a = [ca.SX.sym(n, 3) for n in ("Th", "w", "v", "vd", "g")]
    f = ca.Function("f", a, [nav.specific_force(*a)])
    got = np.array(f([0, 0, 0], [0, 0, 0.2], [3.0, 0, 0], [0, 0, 0], [0, 0, 9.81])).ravel()
    assert got == pytest.approx([0.0, 0.6, -9.81])
    # roll φ = 90°, at rest: gravity along body y, f = −Rᵀ g = [0, −g, 0]
    got = np.array(f([math.pi / 2, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 9.81])).ravel()
    assert got == pytest.approx([0.0, -9.81, 0.0], abs=1e-12)


def test_ins_with_another_gravity_and_its_measurement():
    m = nav.ins(g=9.7)
    assert m.state_names == nav.POSITION + nav.VELOCITY_N
    assert m.input_names == nav.SPECIFIC_FORCE + nav.ACC_NOISE + nav.GNSS_NOISE
    assert m.param_names == nav.ATTITUDE and m.output_names == nav.Z1
    rng = np.random.default_rng(22)
    Th, z2, w2, w1 = (rng.uniform(-1.2, 1.2, 3) for _ in range(4))
    pn, vn = rng.normal(size=3), rng.normal(size=3)
    x, u = np.concatenate([pn, vn]), np.concatenate([z2, w2, w1])
    R = R_np(*Th)
    np.testing.assert_allclose(m.xdot(x, u, Th)[3:], R @ (z2 - w2) + [0, 0, 9.7], atol=1e-12)
    np.testing.assert_allclose(np.array(m.h(x, u, Th)).ravel(), pn + w1, atol=1e-14)
    for bad in (0.0, -9.81):
        with pytest.raises(ParameterError, match="'g'"):
            nav.ins(g=bad)
    assert nav.G == 9.81


def _theta(t):
    return np.array([0.15 * np.sin(2 * np.pi * t / 40), 0.08 * np.sin(2 * np.pi * t / 65),
                     0.3 + 0.01 * t + 0.4 * np.sin(2 * np.pi * t / 120)])


@pytest.mark.parametrize("t", [0.0, 7.3, 31.0, 95.5])
def test_manoeuvre_attitude_rates_and_force(t):
    f = nav.manoeuvre()
    Th, om, tau = (np.array(a).ravel() for a in f(t))
    np.testing.assert_allclose(Th, _theta(t), rtol=1e-14, atol=1e-15)
    h = 1e-5
    Th_dot = (_theta(t + h) - _theta(t - h)) / (2 * h)
    np.testing.assert_allclose(T_np(*Th[:2]) @ om, Th_dot, rtol=1e-8, atol=1e-10)
    D = nav.remus100_MD(1.5)[1]
    v_ref = [1.5, 0.3 * math.sin(2 * math.pi * t / 50), 0.2 * math.sin(2 * math.pi * t / 70)]
    np.testing.assert_allclose(tau, D @ v_ref, rtol=1e-13, atol=1e-14)
    # a given D and speed
    D2 = np.diag([1.0, 2.0, 3.0])
    tau2 = np.array(nav.manoeuvre(D=D2, u0=2.0)(t)[2]).ravel()
    v2 = [2.0, v_ref[1], v_ref[2]]
    np.testing.assert_allclose(tau2, D2 @ v2, rtol=1e-13, atol=1e-14)
    tau3 = np.array(nav.manoeuvre(u0=2.0)(t)[2]).ravel()
    np.testing.assert_allclose(tau3, nav.remus100_MD(2.0)[1] @ v2, rtol=1e-13, atol=1e-14)


def test_check_M_D_singular_value_ratio_at_its_threshold_both_sides():
    # the rule: refused when σ_min <= 1e-12 σ_max. σ = (2, 2, 2e-12) is exactly at it (2e-12 is
    # 1e-12·2 in binary too: the same product), σ_min one part in 1e6 above it is accepted
    with pytest.raises(ParameterError, match="nonsingular") as e:
        nav.check_M_D(np.diag([2.0, 2.0, 1e-12 * 2.0]), np.eye(3))
    assert e.value.name == "M"
    M, _ = nav.check_M_D(np.diag([2.0, 2.0, 2.000002e-12]), np.eye(3))
    assert M[2, 2] == 2.000002e-12
    # the zero matrix has no scale of its own (σ_max = 0): refused, not divided by zero
    with pytest.raises(ParameterError, match="nonsingular"):
        nav.check_M_D(np.zeros((3, 3)), np.eye(3))
    # a 3x3 D of any rank is accepted (only M must be invertible)
    nav.check_M_D(np.eye(3), np.zeros((3, 3)))


@pytest.mark.parametrize("shape", [(3,), (3, 4), (4, 3), (1, 3, 3)])
def test_check_M_D_refuses_other_shapes_naming_the_shape(shape):
    with pytest.raises(ParameterError, match=r"3x3 matrix") as e:
        nav.check_M_D(np.ones(shape), np.eye(3))
    assert e.value.name == "M" and str(shape) in str(e.value)
    with pytest.raises(ParameterError, match=r"3x3 matrix") as e:
        nav.check_M_D(np.eye(3), np.ones(shape))
    assert e.value.name == "D"
