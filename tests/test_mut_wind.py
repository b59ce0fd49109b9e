"""Mutation-score tests of gnc_sym/wind.py (issue 24).

Independent sources: rotations written out here by hand (a pitch θ of a level air velocity gives
α = θ, a yaw ψ gives β = −ψ), the wind triangle closed again by vector addition, the book's
Dryden transfer functions typed here (numerator, denominator), the stationary covariance by
scipy's Lyapunov solver and the one-step covariance C e^{Ah} P C^T by scipy's expm, the
generator's seeding worked in Python integers.
"""
import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from gnc_sym.errors import ParameterError
from gnc_sym.wind import GUSTS, dryden, dryden_gusts, heading_for_course, wind_triangle


def _rot(phi, theta, psi):
    """R_b^n = Rz(psi) Ry(theta) Rx(phi), written out here."""
    cz, sz, cy, sy, cx, sx = (math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta),
                              math.cos(phi), math.sin(phi))
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


def test_wind_triangle_pitch_gives_alpha_and_yaw_gives_beta():
    # level air velocity 20 m/s north, nose up by theta: u_r = 20 cos, w_r = 20 sin, alpha = theta
    t = wind_triangle([23.0, 1.0, 0.0], [3.0, 1.0, 0.0], [0.0, 0.12, 0.0])
    assert t["alpha"] == pytest.approx(0.12, abs=1e-12) and t["beta"] == pytest.approx(0.0, abs=1e-12)
    assert (t["u_r"], t["v_r"], t["w_r"]) == pytest.approx((20 * math.cos(0.12), 0.0,
                                                            20 * math.sin(0.12)), abs=1e-12)
    # yawed right by psi with the air velocity north: v_r = -20 sin psi, beta = -psi
    t = wind_triangle([20.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.2])
    assert t["beta"] == pytest.approx(-0.2, abs=1e-12) and t["alpha"] == pytest.approx(0.0, abs=1e-12)
    assert t["crab"] == pytest.approx(-0.2, abs=1e-12)


VG, W, TH = [14.0, -9.0, -1.5], [-3.0, 4.0, 0.5], [0.2, 0.07, -0.6]


def _by_hand():
    var = np.array(VG) - np.array(W)
    ur, vr, wr = _rot(*TH).T @ var
    Va, Vg = np.linalg.norm(var), np.linalg.norm(VG)
    chi = math.atan2(VG[1], VG[0])
    return {"V_a": Va, "alpha": math.atan2(wr, ur), "beta": math.asin(vr / Va), "V_g": Vg,
            "chi": chi, "gamma": math.asin(1.5 / Vg), "gamma_a": math.asin(2.0 / Va),
            "crab": chi - TH[2], "u_r": ur, "v_r": vr, "w_r": wr}


def test_wind_triangle_general_case_numbers_and_casadi():
    want = _by_hand()
    got = wind_triangle(VG, W, TH)
    assert set(got) == set(want)
    for k in want:
        assert isinstance(got[k], float), k
        assert got[k] == pytest.approx(want[k], abs=1e-12), k
    syms = [ca.SX.sym(f"a{i}") for i in range(9)]
    out = wind_triangle(syms[0:3], syms[3:6], syms[6:9])
    f = ca.Function("f", syms, [out[k] for k in want])
    vals = f(*VG, *W, *TH)
    for k, v in zip(want, vals):
        assert float(v) == pytest.approx(want[k], abs=1e-12), k


@pytest.mark.parametrize("chi, Va, wn, we", [(0.7, 25.0, -4.0, 6.0), (-2.5, 18.0, 5.0, 3.0),
                                             (3.0, 30.0, 0.0, -12.0)])
def test_heading_for_course_closes_the_triangle(chi, Va, wn, we):
    psi, Vg = heading_for_course(chi, Va, wn, we)
    # air velocity plus wind is the ground velocity Vg (cos chi, sin chi), by vector addition
    gv = np.array([Va * math.cos(psi) + wn, Va * math.sin(psi) + we])
    assert gv == pytest.approx([Vg * math.cos(chi), Vg * math.sin(chi)], abs=1e-10)
    assert Vg > 0
    s = [ca.SX.sym(n) for n in "abcd"]
    f = ca.Function("f", s, list(heading_for_course(*s)))
    p2, v2 = f(chi, Va, wn, we)
    assert (float(p2), float(v2)) == pytest.approx((psi, Vg), abs=1e-12)


def test_heading_for_course_wind_equal_to_airspeed_refused_and_below_accepted():
    with pytest.raises(ParameterError, match="'wind': must be below the airspeed"):
        heading_for_course(0.0, 25.0, 15.0, 20.0)        # |w| = 25 exactly
    psi, Vg = heading_for_course(0.0, 25.0, 15.0, 19.99)
    assert math.isfinite(psi) and Vg > 0
    with pytest.raises(ParameterError, match="'Va'"):
        heading_for_course(0.0, 0.0, 0.0, 0.0)


def _tf(sys, i, s):
    return complex(sys.C[i] @ np.linalg.solve(s * np.eye(5) - sys.A, sys.B[:, i]))


def test_dryden_overrides_reach_the_filters():
    Va = 22.0
    fig = dict(L_u=150.0, L_v=120.0, L_w=40.0, sigma_u=0.8, sigma_v=1.3, sigma_w=0.5)
    sys = dryden(Va, "none", **fig)
    for s in (0.3j, 1.1j, 0.05 + 2.0j):
        a = Va / fig["L_u"]
        assert _tf(sys, 0, s) == pytest.approx(fig["sigma_u"] * math.sqrt(2 * Va / fig["L_u"])
                                               / (s + a), rel=1e-12)
        for i, (L, sg) in ((1, ("L_v", "sigma_v")), (2, ("L_w", "sigma_w"))):
            a = Va / fig[L]
            g = fig[sg] * math.sqrt(3 * Va / fig[L])
            assert _tf(sys, i, s) == pytest.approx(g * (s + a / math.sqrt(3)) / (s + a) ** 2,
                                                   rel=1e-12)
    # the cross terms are zero: noise n_v drives only v_wg
    for i in range(3):
        for j in range(3):
            if i != j:
                G = sys.C[i] @ np.linalg.solve(0.7j * np.eye(5) - sys.A, sys.B[:, j])
                assert abs(G) == 0.0
    assert sys.state_names == ["x_u", "x_v1", "x_v2", "x_w1", "x_w2"]
    assert sys.input_names == ["n_u", "n_v", "n_w"] and sys.output_names == ["u_wg", "v_wg", "w_wg"]


def test_dryden_figure_domains():
    assert np.all(dryden(25.0, "light", sigma_w=0.0).C[2] == 0)     # sigma 0 allowed
    with pytest.raises(ParameterError, match="'L_w'"):
        dryden(25.0, L_w=0.0)                                        # a length must be > 0
    with pytest.raises(ParameterError, match="'sigma_u'"):
        dryden(25.0, sigma_u=-1.0)
    # the tables are not changed by an override
    dryden(25.0, "light", sigma_u=9.0)
    assert GUSTS["light"]["sigma_u"] == 1.06


def test_dryden_gusts_bad_input_and_shapes():
    with pytest.raises(ParameterError, match="'N'"):
        dryden_gusts(25.0, 0, 0.1, seed=1)
    with pytest.raises(ParameterError, match="'h'"):
        dryden_gusts(25.0, 5, 0.0, seed=1)
    assert dryden_gusts(25.0, 1, 0.1, seed=1).shape == (1, 3)


def test_dryden_gusts_step_with_the_exact_covariance():
    Va, h, N = 25.0, 0.5, 40_000
    sys = dryden(Va, "moderate")
    P = sla.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
    S0 = sys.C @ P @ sys.C.T                                         # stationary covariance
    S1 = sys.C @ sla.expm(sys.A * h) @ P @ sys.C.T                   # E[y_{k+1} y_k^T]
    y = dryden_gusts(Va, N, h, seed=11, intensity="moderate")
    y0, y1 = y[:-1], y[1:]
    n = len(y0)
    assert np.diag(y0.T @ y0 / n) == pytest.approx(np.diag(S0), rel=0.08)
    assert np.diag(y1.T @ y0 / n) == pytest.approx(np.diag(S1), rel=0.1)
    assert np.abs(y.mean(axis=0)) == pytest.approx(0.0, abs=0.12)
    # the three gust components are independent processes
    assert abs(np.corrcoef(y[:, 0], y[:, 2])[0, 1]) < 0.05


def test_dryden_model_seed_is_floored_and_gusts_have_zero_mean():
    from gnc_sym.simulate import simulate
    from gnc_sym.wind import dryden_model

    m = dryden_model(25.0, 0.05, "light")
    st = m.step(0.05)
    x0 = {n: 0.0 for n in m.state_names}
    a = simulate(st, x0, 3, params={"seed": 7.0})
    b = simulate(st, x0, 3, params={"seed": 7.6})
    assert all(np.array_equal(a[f"mrg_{i}"], b[f"mrg_{i}"]) for i in range(6))
    r = simulate(st, x0, 60_000, params={"seed": 3})
    f = GUSTS["light"]
    for k, sg, L in (("u_wg", f["sigma_u"], f["L_u"]), ("v_wg", f["sigma_v"], f["L_v"]),
                     ("w_wg", f["sigma_w"], f["L_w"])):
        g = np.asarray(r[k])[1000:]
        # mean zero within a few standard errors of a correlated sequence (time constant L/Va)
        se = sg * math.sqrt(2 * L / 25.0 / (0.05 * len(g)))
        assert abs(g.mean()) < 5 * se, k


def test_dryden_gusts_first_sample_is_stationary_not_at_rest():
    # started from the stationary covariance, the first sample of each seed is N(0, sigma^2);
    # over 60 seeds the sample variance lies in [0.45, 1.7] sigma^2 (chi-square, 60 dof, the
    # 99.9 % interval is about [0.5, 1.6]); a start from rest would give exactly 0
    f = GUSTS["light"]
    y0 = np.array([dryden_gusts(25.0, 1, 0.01, seed=s)[0] for s in range(60)])
    sig2 = np.array([f["sigma_u"], f["sigma_v"], f["sigma_w"]]) ** 2
    ratio = (y0 ** 2).mean(axis=0) / sig2
    assert np.all((ratio > 0.45) & (ratio < 1.7)), ratio


# [BM12] Table 4.1, low altitude (50 m), typed here (also /work/shared/reference): L in m, σ in m/s
BOOK = {"none": (200.0, 200.0, 50.0, 0.0, 0.0, 0.0),
        "light": (200.0, 200.0, 50.0, 1.06, 1.06, 0.7),
        "moderate": (200.0, 200.0, 50.0, 2.12, 2.12, 1.4)}


@pytest.mark.parametrize("intensity", sorted(BOOK))
def test_each_intensity_is_the_books_figures(intensity):
    """The filters of each named intensity are the book's transfer functions with Table 4.1's
    figures (not the module's own table read back)."""
    Lu, Lv, Lw, su, sv, sw = BOOK[intensity]
    Va = 25.0
    sys = dryden(Va, intensity)
    for s in (0.2j, 1.5j, 0.1 + 0.7j):
        assert _tf(sys, 0, s) == pytest.approx(su * math.sqrt(2 * Va / Lu) / (s + Va / Lu),
                                               rel=1e-12, abs=1e-300)
        for i, L, sg in ((1, Lv, sv), (2, Lw, sw)):
            a = Va / L
            assert _tf(sys, i, s) == pytest.approx(
                sg * math.sqrt(3 * Va / L) * (s + a / math.sqrt(3)) / (s + a) ** 2,
                rel=1e-12, abs=1e-300)
    # the poles, which the σ = 0 of "none" leaves visible: -Va/L_u and the double -Va/L_v, -Va/L_w
    np.testing.assert_allclose(sorted(np.linalg.eigvals(sys.A).real),
                               sorted([-Va / Lu, -Va / Lv, -Va / Lv, -Va / Lw, -Va / Lw]),
                               rtol=1e-6)


def test_mrg_step_wraps_a_remainder_of_minus_one():
    """MRG32k3a's first component at the state where its remainder is exactly -1 (810728 s0 = 1
    mod m1, s1 = 0): wrapped to m1 - 1, as L'Ecuyer's recurrence in Python integers gives."""
    from gnc_sym.wind import _mrg_step

    m1, m2 = 4294967087, 4294944443
    s0 = pow(810728, -1, m1)
    s = [s0, 0, 5, 1, 2, 3]
    nxt, u = _mrg_step([ca.DM(float(v)) for v in s])
    p1 = (1403580 * s[1] - 810728 * s[0]) % m1          # Python's % is never negative
    p2 = (527612 * s[5] - 1370589 * s[3]) % m2
    assert p1 == m1 - 1
    assert [float(v) for v in nxt] == [0.0, 5.0, float(p1), 2.0, 3.0, float(p2)]
    d = p1 - p2
    assert float(u) == (d if d > 0 else d + m1) / (m1 + 1)


def test_mrg_step_output_when_both_components_agree():
    """p1 = p2 (here both 0: s0 = s1 = 0 and s3 = s5 = 0, each component still not all zero):
    L'Ecuyer's reference gives (p1 - p2 + m1) / (m1 + 1), not 0 (u stays inside (0, 1))."""
    from gnc_sym.wind import _mrg_step

    m1 = 4294967087
    nxt, u = _mrg_step([ca.DM(float(v)) for v in (0, 0, 7, 0, 9, 0)])
    assert [float(v) for v in nxt] == [0.0, 7.0, 0.0, 9.0, 0.0, 0.0]
    assert float(u) == m1 / (m1 + 1)
