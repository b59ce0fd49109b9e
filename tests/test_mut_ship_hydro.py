"""models/ship_hydro.py called directly, against hand formulas (issue 24 mutation tests).

Problem 4's tests reach this module through problem4.solve at fixed inputs; here every function
is called with other inputs and checked against formulas typed from its sources ([F21] Ch. 3-6,
MSS otter.m, actuator-disc theory, Lamb's spheroid) or against an independent route (the
retardation kernel K(jω) in complex arithmetic, the kinetic energy invariance, the sphere limit).
"""
import math

import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.models import ship_hydro as hydro

RHO, G = 1025.0, 9.81


def test_constants():
    assert (hydro.RHO, hydro.G) == (1025.0, 9.81)
    o = hydro.OTTER
    assert (o["L"], o["B"], o["m"], o["mp_max"]) == (2.0, 1.08, 55.0, 45.0)
    assert o["R44"] == pytest.approx(0.432) and o["R55"] == o["R66"] == pytest.approx(0.5)


def test_natural_period_and_its_refusal():
    # T = 2π √((3 + 1)/16) = π
    assert hydro.natural_period(3.0, 1.0, 16.0) == pytest.approx(math.pi, rel=1e-15)
    for bad in (0.0, -1.0):
        with pytest.raises(ParameterError, match="restoring"):
            hydro.natural_period(3.0, 1.0, bad)


def _otter(mp, rp, rho=RHO, g=G):
    """MSS otter.m hydrostatics as the docstring states them, every field (y offsets too)."""
    m, L, Bp, yp, Cw, Cb = 55.0, 2.0, 0.25, 0.395, 0.75, 0.4
    rg_h = np.array([0.2, 0.0, -0.2])
    M = m + mp
    nabla = M / rho
    T = nabla / (2 * Cb * Bp * L)
    T0 = m / rho / (2 * Cb * Bp * L)
    Aw = Cw * L * Bp
    IT = 2 * L * Bp**3 / 12 * 6 * Cw**3 / ((1 + Cw) * (1 + 2 * Cw)) + 2 * Aw * yp**2
    IL = 0.8 * 2 * Bp * L**3 / 12
    KB = (2.5 * T - nabla / (2 * L * Bp)) / 3
    rg = (m * rg_h + mp * np.asarray(rp)) / M
    KG = T0 - rg[2]
    dh, dp = rg_h - rg, np.asarray(rp) - rg
    Ix = m * 0.432**2 + m * (dh[1]**2 + dh[2]**2) + mp * (dp[1]**2 + dp[2]**2)
    Iy = m * 0.25 + m * (dh[0]**2 + dh[2]**2) + mp * (dp[0]**2 + dp[2]**2)
    GMT, GML = KB + IT / nabla - KG, KB + IL / nabla - KG
    C44, C55 = rho * g * nabla * GMT, rho * g * nabla * GML
    return {"mass": M, "nabla": nabla, "draft": T, "KB": KB, "BM_T": IT / nabla,
            "BM_L": IL / nabla, "KG": KG, "GM_T": GMT, "GM_L": GML, "I_x": Ix, "I_y": Iy,
            "A44": 0.2 * Ix, "A55": 0.8 * Iy, "C44": C44, "C55": C55,
            "T_roll": 2 * math.pi * math.sqrt(1.2 * Ix / C44),
            "T_pitch": 2 * math.pi * math.sqrt(1.8 * Iy / C55)}


@pytest.mark.parametrize("mp, rp, rho, g", [
    (20.0, (0.3, 0.1, -0.5), RHO, G), (45.0, None, 1000.0, 9.80665), (0.0, None, RHO, G)])
def test_otter_load_condition_every_field(mp, rp, rho, g):
    got = hydro.otter_load_condition(mp, rp, rho=rho, g=g)
    want = _otter(mp, (0.05, 0.0, -0.35) if rp is None else rp, rho, g)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-12), k
    assert got["mp"] == mp and got["rp"] == list((0.05, 0.0, -0.35) if rp is None else rp)


@pytest.mark.parametrize("bad", [-0.1, 45.1])
def test_otter_payload_range(bad):
    with pytest.raises(ParameterError, match="mp"):
        hydro.otter_load_condition(bad)


def test_roll_pitch_model_defaults_and_dynamics():
    m = hydro.roll_pitch_model()
    assert m.state_names == ["phi", "p", "theta", "q"]
    assert m.defaults() == {"I44": 12.3, "I55": 24.7, "C44": 1.08e3, "C55": 2.55e3}
    x = m.xdot([0.3, 0.1, -0.2, 0.05], None, {"I44": 2.0, "C44": 10.0, "I55": 4.0, "C55": 20.0})
    assert x == pytest.approx([0.1, -10 * math.sin(0.3) / 2, 0.05, -20 * math.sin(-0.2) / 4])


@pytest.mark.parametrize("w", [0.3, 2.0, 8.0, 31.0])
def test_radiation_added_mass_is_the_kernel_in_complex_arithmetic(w):
    A_inf, A_0, wr, zr = 2.0, 5.0, 8.0, 0.7
    b = (A_0 - A_inf) * wr**2
    K = b * 1j * w / ((1j * w) ** 2 + 2 * zr * wr * 1j * w + wr**2)   # K(jω) = B + jω (A − A∞)
    A, B = hydro.radiation_added_mass(w, A_inf, A_0, wr, zr)
    assert isinstance(A, float) and isinstance(B, float)
    assert B == pytest.approx(K.real, rel=1e-12)
    assert A == pytest.approx(A_inf + K.imag / w, rel=1e-12)
    Aa, Ba = hydro.radiation_added_mass(np.array([w, w]), A_inf, A_0, wr, zr)
    assert Aa.shape == (2,) and Aa[1] == pytest.approx(A) and Ba[0] == pytest.approx(B)


def test_natural_period_fixed_point_constant_and_varying_added_mass():
    # constant A: ω = √(C/(I + A)) = √(16/4) = 2, T = π
    T, w = hydro.natural_period_fixed_point(3.0, 16.0, lambda w: 1.0)
    assert (T, w) == pytest.approx((math.pi, 2.0), rel=1e-12)
    # A(ω) = ω: ω² (3 + ω) = 16 -> ω = 2 (8 + 4·... check: 4·5 = 20), solve ω³ + 3ω² − 16 = 0
    T, w = hydro.natural_period_fixed_point(3.0, 16.0, lambda w: w)
    root = max(r.real for r in np.roots([1, 3, 0, -16]) if abs(r.imag) < 1e-12)
    assert w == pytest.approx(root, rel=1e-12) and T == pytest.approx(2 * math.pi / root)


def _H(r):
    x, y, z = r
    S = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.block([[np.eye(3), S.T], [np.zeros((3, 3)), np.eye(3)]])


def test_transform_mass_matrix_and_kinetic_energy():
    rng = np.random.default_rng(31)
    A = rng.normal(size=(6, 6))
    M = A @ A.T + 6 * np.eye(6)
    r = [0.3, -0.2, 0.5]
    M2 = hydro.transform_mass_matrix(M, r)
    assert M2 == pytest.approx(_H(r).T @ M @ _H(r), rel=1e-13)
    nu = rng.normal(size=6)
    assert hydro.kinetic_energy(M, nu) == pytest.approx(0.5 * nu @ M @ nu, rel=1e-14)
    # the same motion: ½ ν_Pᵀ M_P ν_P = ½ ν_Oᵀ M_O ν_O with ν_P = H(r) ν_O
    assert hydro.kinetic_energy(M2, nu) == pytest.approx(hydro.kinetic_energy(M, _H(r) @ nu))


def test_slipstream_lift_slope_and_rudder_lift_with_other_inputs():
    # V_s = √(V_a² + 8 T/(ρ π D²)): V_a = 3, T = 1000, D = 0.5, ρ = 1000
    Vs = math.sqrt(9 + 8000 / (1000 * math.pi * 0.25))
    assert hydro.slipstream_speed(3.0, 1000.0, 0.5, rho=1000.0) == pytest.approx(Vs, rel=1e-14)
    assert hydro.slipstream_speed(3.0, 0.0, 0.5) == pytest.approx(3.0)
    assert hydro.slipstream_speed(0.0, 1000.0, 0.5) == pytest.approx(
        math.sqrt(8000 / (RHO * math.pi * 0.25)))
    # Λ = 2: C_Lα = 1.8π·2/(1.8 + √8)
    cla = 1.8 * math.pi * 2 / (1.8 + math.sqrt(8))
    assert hydro.lift_slope(2) == pytest.approx(cla, rel=1e-14)
    assert hydro.rudder_lift(4.0, 0.1, 2.0, 2.0) == pytest.approx(0.5 * RHO * 2 * cla * 0.1 * 16)
    assert hydro.rudder_lift(4.0, 0.1, 2.0, 2.0, rho=1000.0) == pytest.approx(
        0.5 * 1000 * 2 * cla * 0.1 * 16)


def test_spheroid_near_sphere_and_its_fields():
    # the sphere: k1 = k2 = 1/2 (added mass half the displaced mass), k' = 0
    s = hydro.spheroid_added_mass(1.0 + 1e-4, 1.0)
    assert s["k1"] == pytest.approx(0.5, abs=1e-4) and s["k2"] == pytest.approx(0.5, abs=1e-4)
    assert abs(s["k_prime"]) < 1e-3
    s = hydro.spheroid_added_mass(0.8, 0.095, rho=1000.0)
    m = 4 / 3 * math.pi * 1000 * 0.8 * 0.095**2
    Iz = m * (0.64 + 0.095**2) / 5
    assert (s["m"], s["Iz"]) == pytest.approx((m, Iz), rel=1e-14)
    assert s["Xudot"] == pytest.approx(-s["k1"] * m) and s["Yvdot"] == pytest.approx(-s["k2"] * m)
    assert s["Nrdot"] == pytest.approx(-s["k_prime"] * Iz)
    # Lamb's table, a/b = 5: k1 = 0.059, k2 = 0.895, k' = 0.701
    L5 = hydro.spheroid_added_mass(5.0, 1.0)
    assert (L5["k1"], L5["k2"], L5["k_prime"]) == pytest.approx((0.059, 0.895, 0.701), abs=1.5e-3)


@pytest.mark.parametrize("a, b", [(1.0, 1.0), (1.0, 2.0), (1.0, 0.0), (1.0, -0.5)])
def test_spheroid_refuses_non_prolate(a, b):
    with pytest.raises(ParameterError, match="a > b > 0"):
        hydro.spheroid_added_mass(a, b)


@pytest.mark.parametrize("munk", [True, False])
def test_munk_model_against_the_equations(munk):
    s = hydro.spheroid_added_mass(0.6, 0.1)
    mod = hydro.munk_surge_sway_yaw(munk=munk, a=0.6, b=0.1, T_surge=4.0, T_sway=2.0, T_yaw=3.0)
    assert mod.name == ("munk_surge_sway_yaw" if munk else "surge_sway_yaw_no_munk")
    assert mod.param_names == ["m", "Iz", "Xudot", "Yvdot", "Nrdot", "Xu", "Yv", "Nr"]
    m, Iz, Xud, Yvd, Nrd = s["m"], s["Iz"], s["Xudot"], s["Yvdot"], s["Nrdot"]
    Xu, Yv, Nr = -(m - Xud) / 4.0, -(m - Yvd) / 2.0, -(Iz - Nrd) / 3.0
    assert mod.defaults() == pytest.approx({"m": m, "Iz": Iz, "Xudot": Xud, "Yvdot": Yvd,
                                            "Nrdot": Nrd, "Xu": Xu, "Yv": Yv, "Nr": Nr}, rel=1e-14)
    u, v, r, tX, tN = 1.3, -0.4, 0.2, 5.0, -0.7
    want = [((m - Yvd) * v * r + Xu * u + tX) / (m - Xud),
            (-(m - Xud) * u * r + Yv * v) / (m - Yvd),
            ((-(Xud - Yvd) * u * v if munk else 0.0) + Nr * r + tN) / (Iz - Nrd)]
    assert mod.xdot([u, v, r], [tX, tN]) == pytest.approx(want, rel=1e-13)
    d = hydro.munk_surge_sway_yaw()
    s0 = hydro.spheroid_added_mass(0.8, 0.095)
    assert d.defaults()["Xu"] == pytest.approx(-(s0["m"] - s0["Xudot"]) / 5.0, rel=1e-14)
    assert d.defaults()["Yv"] == pytest.approx(-(s0["m"] - s0["Yvdot"]) / 1.0, rel=1e-14)
    assert d.defaults()["Nr"] == pytest.approx(-(s0["Iz"] - s0["Nrdot"]) / 1.0, rel=1e-14)
    w = hydro.munk_surge_sway_yaw(rho=1000.0)
    assert w.defaults()["m"] == pytest.approx(4 / 3 * math.pi * 1000 * 0.8 * 0.095**2)


def _lamb_by_quadrature(a, b):
    """Lamb's ellipsoid integrals of a spheroid (semi-axes a, b, b) by quadrature, and the added
    inertia of rotation about z in the a, b form of Lamb (Hydrodynamics, Ch. V: the ellipsoid):

    α₀ = a b² ∫₀^∞ dλ / ((a² + λ)^{3/2} (b² + λ)),  β₀ = a b² ∫₀^∞ dλ / ((a² + λ)^{1/2} (b² + λ)²),
    k' = (a² − b²)² (β₀ − α₀) / ((a² + b²) (2 (a² − b²) − (a² + b²) (β₀ − α₀))).
    """
    from scipy.integrate import quad

    al = a * b**2 * quad(lambda t: 1 / ((a**2 + t) ** 1.5 * (b**2 + t)), 0, np.inf,
                         epsabs=0, epsrel=1e-13)[0]
    be = a * b**2 * quad(lambda t: 1 / ((a**2 + t) ** 0.5 * (b**2 + t) ** 2), 0, np.inf,
                         epsabs=0, epsrel=1e-13)[0]
    d2, s2 = a**2 - b**2, a**2 + b**2
    kp = d2**2 * (be - al) / (s2 * (2 * d2 - s2 * (be - al)))
    return al / (2 - al), be / (2 - be), kp


@pytest.mark.parametrize("a, b", [(1.3, 1.0), (2.0, 1.0), (0.8, 0.095), (5.0, 1.0), (3.0, 2.9)])
def test_spheroid_k_factors_against_lambs_integrals_by_quadrature(a, b):
    # the closed forms in e (the module) against the integrals themselves (a route without e)
    k1, k2, kp = _lamb_by_quadrature(a, b)
    s = hydro.spheroid_added_mass(a, b, rho=1000.0)
    assert (s["k1"], s["k2"], s["k_prime"]) == pytest.approx((k1, k2, kp), rel=1e-8)
    m = 4 / 3 * math.pi * 1000.0 * a * b**2
    Iz = m * (a**2 + b**2) / 5
    assert (s["m"], s["Iz"]) == pytest.approx((m, Iz), rel=1e-14)
    assert (s["Xudot"], s["Yvdot"], s["Nrdot"]) == pytest.approx((-k1 * m, -k2 * m, -kp * Iz),
                                                                 rel=1e-8)


def test_natural_period_fixed_point_below_one_rad_per_s():
    # a ship's roll: ω = √(C/(I + A)) = √(40/160) = 0.5 rad/s, T = 4π (the bracket starts at 1e-9)
    T, w = hydro.natural_period_fixed_point(100.0, 40.0, lambda w: 60.0)
    assert (T, w) == pytest.approx((4 * math.pi, 0.5), rel=1e-12)
    # with the frequency-dependent added mass of the retardation model, against the root of
    # ω² (I + A(ω)) − C found by numpy on a fine grid and refined by bisection in the test
    Aw = lambda w: hydro.radiation_added_mass(w, 40.0, 90.0, 0.6, 0.5)[0]   # noqa: E731
    f = lambda w: w**2 * (100.0 + Aw(w)) - 40.0                            # noqa: E731
    grid = np.linspace(1e-3, 2.0, 4001)
    i = int(np.argmax(np.array([f(x) for x in grid]) > 0))
    lo, hi = grid[i - 1], grid[i]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    T, w = hydro.natural_period_fixed_point(100.0, 40.0, Aw)
    assert w == pytest.approx(lo, rel=1e-12) and T == pytest.approx(2 * math.pi / lo, rel=1e-12)


@pytest.mark.parametrize("frac, found", [(1 / 90, True), (1 / 110, False)])
def test_natural_period_fixed_point_searches_up_to_ten_times_sqrt_c_over_i(frac, found):
    # I + A = I·frac puts the root at √(C/(I frac)) = √(1/frac) √(C/I): 9.49 (inside the
    # documented (0, 10 √(C/I))) and 10.49 (outside: Brent's bracket has no sign change)
    I, C = 4.0, 9.0
    added = lambda w: -I * (1 - frac)   # noqa: E731
    if found:
        T, w = hydro.natural_period_fixed_point(I, C, added)
        assert w == pytest.approx(math.sqrt(C / (I * frac)), rel=1e-12)
    else:
        with pytest.raises(ValueError, match="different signs"):
            hydro.natural_period_fixed_point(I, C, added)
