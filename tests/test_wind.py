"""Wind triangle and Dryden gusts (gnc_sym.wind, [BM12] ch. 4).

Independent sources: the book's transfer functions typed here and evaluated with scipy.signal;
the variance σ² of a Dryden output by the closed form ∫|H|² dω/2π = σ² (checked here by
scipy.integrate too); a Lyapunov solve (scipy) for the stationary covariance; the first-order
autocorrelation e^{−V_a h/L_u}; Welch's PSD estimate of a seeded sequence; the wind triangle of a
5 m/s cross wind worked by hand (V_g = √(25² − 5²), crab asin(5/25)).
"""
import math

import numpy as np
import pytest
import scipy.integrate as si
import scipy.linalg as sla
import scipy.signal as ss

from gnc_sym.errors import ParameterError
from gnc_sym.wind import GUSTS, dryden, dryden_gusts, heading_for_course, wind_triangle


def book_tf(Va, L, sigma, kind):
    a = Va / L
    if kind == "u":
        return [sigma * math.sqrt(2 * Va / L)], [1.0, a]
    g = sigma * math.sqrt(3 * Va / L)
    return [g, g * a / math.sqrt(3)], [1.0, 2 * a, a * a]


@pytest.mark.parametrize("intensity", ["light", "moderate"])
@pytest.mark.parametrize("Va", [18.0, 25.0, 35.0])
def test_dryden_realisation_equals_the_book_and_variance_is_sigma2(intensity, Va):
    f = GUSTS[intensity]
    sys = dryden(Va, intensity)
    w = np.logspace(-3, 2, 60)
    for i, (k, L, s) in enumerate((("u", f["L_u"], f["sigma_u"]), ("v", f["L_v"], f["sigma_v"]),
                                   ("w", f["L_w"], f["sigma_w"]))):
        num, den = book_tf(Va, L, s, k)
        _w, H = ss.freqs(num, den, w)
        G = np.array([sys.C[i] @ np.linalg.solve(1j * wk * np.eye(5) - sys.A, sys.B[:, i])
                      for wk in w])
        assert np.allclose(G, H, rtol=1e-10, atol=1e-14)
        # variance by quadrature of the PSD |H|^2 / (2 pi) over the real line
        var = si.quad(lambda x: abs(ss.freqs(num, den, [x])[1][0]) ** 2 / math.pi, 0, np.inf,
                      limit=400)[0]
        assert var == pytest.approx(s ** 2, rel=1e-6)
    P = sla.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
    assert np.allclose(np.diag(sys.C @ P @ sys.C.T),
                       [f["sigma_u"] ** 2, f["sigma_v"] ** 2, f["sigma_w"] ** 2], rtol=1e-9)


def test_dryden_samples_have_the_process_statistics():
    Va, h, N = 25.0, 0.05, 200_000
    g = dryden_gusts(Va, N, h, seed=3, intensity="light")
    f = GUSTS["light"]
    assert g.shape == (N, 3)
    sig = np.array([f["sigma_u"], f["sigma_v"], f["sigma_w"]])
    assert np.allclose(g.std(axis=0), sig, rtol=0.04)
    # first-order u filter: autocorrelation e^{-Va h / L_u} at lag 1
    u = g[:, 0]
    rho1 = np.corrcoef(u[:-1], u[1:])[0, 1]
    assert rho1 == pytest.approx(math.exp(-Va * h / f["L_u"]), abs=3e-3)
    # Welch PSD (one-sided, m^2/s^2/Hz) against 2 |H(j 2 pi f)|^2 at low frequencies
    fr, Pw = ss.welch(g[:, 2], fs=1 / h, nperseg=4096)
    band = (fr > 0.02) & (fr < 1.0)
    num, den = book_tf(Va, f["L_w"], f["sigma_w"], "w")
    _w, H = ss.freqs(num, den, 2 * np.pi * fr[band])
    ratio = Pw[band] / (2 * np.abs(H) ** 2)
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.08)
    # seeded: same seed, same gusts; another seed, other gusts
    assert np.array_equal(dryden_gusts(Va, 100, h, seed=3), g[:100])
    assert not np.allclose(dryden_gusts(Va, 100, h, seed=4), g[:100])
    assert np.all(dryden_gusts(Va, 10, h, seed=1, intensity="none") == 0)


def test_dryden_bad_input():
    with pytest.raises(ParameterError, match="'gust': must be one of none, light, moderate"):
        dryden(25.0, "strong")
    with pytest.raises(ParameterError, match="'Va': must be > 0"):
        dryden(0.0)
    with pytest.raises(ParameterError, match="'L_q': is not a Dryden figure"):
        dryden(25.0, L_q=3.0)


def test_wind_triangle_cross_wind_by_hand():
    # course north at 25 m/s airspeed, wind 5 m/s towards east
    psi, Vg = heading_for_course(0.0, 25.0, 0.0, 5.0)
    assert psi == pytest.approx(-math.asin(0.2)) and Vg == pytest.approx(math.sqrt(600.0))
    tri = wind_triangle([Vg, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, psi])
    assert tri["V_a"] == pytest.approx(25.0) and tri["V_g"] == pytest.approx(math.sqrt(600))
    assert abs(tri["alpha"]) < 1e-12 and abs(tri["beta"]) < 1e-12
    assert tri["crab"] == pytest.approx(math.asin(0.2)) and tri["chi"] == 0.0
    assert tri["gamma"] == 0.0 and tri["gamma_a"] == 0.0
    # a climb in a sinking air mass: gamma from the ground, gamma_a from the air
    tri = wind_triangle([20.0, 0.0, -2.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    assert tri["gamma"] == pytest.approx(math.asin(2 / math.hypot(20, 2)))
    assert tri["gamma_a"] == pytest.approx(math.asin(3 / math.hypot(20, 3)))


def test_wind_at_or_above_airspeed_refused():
    with pytest.raises(ParameterError, match="'wind': must be below the airspeed Va = 25 m/s"):
        heading_for_course(0.0, 25.0, 20.0, 15.0)


# ------------------------------------------------------------------ gusts inside a compiled loop
def _mrg32k3a_ints(s, n):
    """L'Ecuyer's MRG32k3a in Python integers (the generator's definition), n uniforms."""
    m1, m2 = 4294967087, 4294944443
    x1, x2 = list(s[:3]), list(s[3:])
    out = []
    for _ in range(n):
        p1 = (1403580 * x1[1] - 810728 * x1[0]) % m1
        p2 = (527612 * x2[2] - 1370589 * x2[0]) % m2
        x1 = [x1[1], x1[2], p1]
        x2 = [x2[1], x2[2], p2]
        d = p1 - p2
        out.append((d if d > 0 else d + m1) / (m1 + 1))
    return x1 + x2, out


def test_dryden_model_generator_is_mrg32k3a_exactly():
    from gnc_sym.simulate import simulate
    from gnc_sym.wind import dryden_model

    m = dryden_model(25.0, 0.05, "light")
    st = m.step(0.05)
    r = simulate(st, {n: 0.0 for n in m.state_names}, 3, params={"seed": 42})
    # the state after the first step: seeded from 42, then six generator steps per sample
    m1, m2 = 4294967087, 4294944443
    consts = ((69069, 12345), (1664525, 1013904223), (22695477, 1), (1103515245, 12345),
              (134775813, 1), (214013, 2531011))
    s0 = [1 + (42 * c + d) % ((m1 if i < 3 else m2) - 1) for i, (c, d) in enumerate(consts)]
    s, _u = _mrg32k3a_ints(s0, 6)
    got = [r[f"mrg_{i}"][1] for i in range(6)]
    assert got == [float(v) for v in s]
    s2, _u = _mrg32k3a_ints(s, 12)
    assert [r[f"mrg_{i}"][3] for i in range(6)] == [float(v) for v in s2]


def test_dryden_model_gusts_have_the_process_variance():
    from gnc_sym.simulate import simulate
    from gnc_sym.wind import dryden_model

    m = dryden_model(25.0, 0.05, "moderate")
    st = m.step(0.05)
    f = GUSTS["moderate"]
    runs = []
    for seed in (1, 2):
        r = simulate(st, {n: 0.0 for n in m.state_names}, 150_000, params={"seed": seed})
        runs.append(np.column_stack([r["u_wg"], r["v_wg"], r["w_wg"]])[2000:])
    for g in runs:
        assert np.allclose(g.std(axis=0), [f["sigma_u"], f["sigma_v"], f["sigma_w"]], rtol=0.06)
    assert abs(np.corrcoef(runs[0][:, 0], runs[1][:, 0])[0, 1]) < 0.05
