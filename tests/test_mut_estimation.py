"""Mutation-driven tests of gnc_sym/estimation.py (issue 24): one scalar Kalman step worked by
hand, the LTV matrices of a small model by hand, observers as Models by hand, and every refusal
by its rule."""
import casadi as ca
import numpy as np
import pytest

from gnc_sym import estimation as est
from gnc_sym.errors import DesignError, ModelError, ParameterError
from gnc_sym.model import Model


def _tracker():
    """ṗ = v + c·a_m, v̇ = −v/tau + w; z = p + 2 u_m + e (c, tau parameters; by hand below)."""
    m = Model("trk")
    p, v = m.state("p", "m"), m.state("v", "m/s")
    a, w, e = m.input("a_m", "m/s^2"), m.input("w", "m/s^2"), m.input("e", "m")
    c, tau = m.param("c", 0.5), m.param("tau", 4.0)
    m.set_dynamics(p=v + c * a, v=-v / tau + w)
    m.output("z", p + 2 * a + e, unit="m")
    return m


def test_ltv_matrices_by_hand_and_by_name():
    ltv = est.ltv_matrices(_tracker(), ["a_m"], ["w"], ["e"])
    assert (ltv.nx, ltv.nu, ltv.nv, ltv.nz) == (2, 1, 1, 1)
    M = ltv.at({"c": 0.5, "tau": 4.0})
    np.testing.assert_array_equal(M["A"], [[0.0, 1.0], [0.0, -0.25]])
    np.testing.assert_array_equal(M["B"], [[0.5], [0.0]])
    np.testing.assert_array_equal(M["E"], [[0.0], [1.0]])
    np.testing.assert_array_equal(M["C"], [[1.0, 0.0]])
    np.testing.assert_array_equal(M["D"], [[2.0]])
    np.testing.assert_array_equal(M["F"], [[0.0]])
    np.testing.assert_array_equal(M["G"], [[1.0]])
    M2 = ltv.at([2.0, 1.0])                               # in the order of param_names
    assert M2["B"][0, 0] == 2.0 and M2["A"][1, 1] == -1.0
    with pytest.raises(ModelError, match=r"unknown \['k'\]"):
        ltv.at({"c": 0.5, "tau": 4.0, "k": 1.0})
    with pytest.raises(ModelError, match=r"missing \['tau'\]"):
        ltv.at({"c": 0.5})
    with pytest.raises(ModelError, match="2 parameter values needed"):
        ltv.at([1.0])
    with pytest.raises(ValueError, match="exactly one role"):
        est.ltv_matrices(_tracker(), ["a_m"], ["w"])
    with pytest.raises(ValueError, match="exactly one role"):
        est.ltv_matrices(_tracker(), ["a_m", "w"], ["w"], ["e"])


def test_ltv_matrices_refuse_an_affine_term():
    m = Model("aff")
    x, u = m.state("x"), m.input("u")
    m.set_dynamics(x=-x + u + 1.0)
    with pytest.raises(DesignError, match="not zero at the origin"):
        est.ltv_matrices(m, ["u"], [])
    m2 = Model("aff2")
    x, u = m2.state("x"), m2.input("u")
    m2.set_dynamics(x=-x + u)
    m2.output("y", x + 1e-3)
    with pytest.raises(DesignError, match="not zero at the origin"):
        est.ltv_matrices(m2, ["u"], [])


def test_discretise_scalar_by_hand_and_refusal():
    """ẋ = −a x + b u + e v: Φ = e^{−ah}, Γ = b(1 − e^{−ah})/a, Q_d = e² q (1 − e^{−2ah})/(2a)."""
    a, b, e, q, h = 0.8, 2.0, 1.5, 0.3, 0.2
    Phi, Gam, Qd = (float(M) for M in est.discretise([[-a]], [[b]], [[e]], [[q]], h, order=12))
    assert Phi == pytest.approx(np.exp(-a * h), rel=1e-13)
    assert Gam == pytest.approx(b * (1 - np.exp(-a * h)) / a, rel=1e-13)
    assert Qd == pytest.approx(e * e * q * (1 - np.exp(-2 * a * h)) / (2 * a), rel=1e-12)
    # order 1: Φ = 1 − ah, Γ = b(h − a h²/2), Q_d = e²q(h − a h²) (the series by hand)
    Phi1, Gam1, Qd1 = (float(M) for M in est.discretise([[-a]], [[b]], [[e]], [[q]], h, order=1))
    assert Phi1 == pytest.approx(1 - a * h, rel=1e-14)
    assert Gam1 == pytest.approx(b * (h - a * h * h / 2), rel=1e-14)
    assert Qd1 == pytest.approx(e * e * q * (h - a * h * h), rel=1e-14)
    for bad in (0.0, -0.1):
        with pytest.raises(ParameterError, match="'h': must be > 0"):
            est.discretise([[-a]], [[b]], [[e]], [[q]], bad)


def _scalar_step(x, P, z, u, a, b, q, r, d=0.0):
    """One update-then-predict of the scalar filter, by hand."""
    K = P / (P + r)
    xp = x + K * (z - x - d * u)
    Pp = (1 - K) ** 2 * P + K * K * r
    return a * xp + b * u, a * a * Pp + q, xp, Pp


@pytest.mark.parametrize("update", ["joseph", "ud"])
def test_scalar_filter_by_hand_with_feedthrough_and_mask(update):
    a, b, q, r, d = 0.9, 0.5, 0.04, 0.25, 0.3
    kf = est.discrete_kalman_filter([[a]], [[b]], [[1.0]], [[q]], [r], D=[[d]], names=["p"],
                                    update=update)
    assert kf.names == ["p"] and (kf.nx, kf.nu, kf.nz, kf.npar) == (1, 1, 1, 0)
    z, u = [1.0, 0.4, -0.2], [0.2, -1.0, 0.5]
    out = kf.filter(np.array(z)[:, None], [0.1], [[2.0]], u=np.array(u)[:, None],
                    mask=[[1], [0], [1]])
    x, P = 0.1, 2.0
    for k in range(3):
        if k == 1:                    # masked: the prior is kept
            xp, Pp = x, P
            xn, Pn = a * x + b * u[k], a * a * P + q
        else:
            xn, Pn, xp, Pp = _scalar_step(x, P, z[k], u[k], a, b, q, r, d)
        assert out["x_post"][k, 0] == pytest.approx(xp, rel=1e-12)
        assert out["P_post"][k, 0, 0] == pytest.approx(Pp, rel=1e-12)
        assert out["x_prior"][k + 1, 0] == pytest.approx(xn, rel=1e-12)
        assert out["P_prior"][k + 1, 0, 0] == pytest.approx(Pn, rel=1e-12)
        x, P = xn, Pn
    assert out["x_prior"][0, 0] == 0.1 and out["P_prior"][0, 0, 0] == 2.0
    assert out["names"] == ["p"]
    assert out["x_post"].shape == (3, 1) and out["P_prior"].shape == (4, 1, 1)
    # predict and update alone
    xp, Pp = kf.predict(1.0, 2.0, 0.5, np.zeros(0))
    assert float(xp) == pytest.approx(a + b * 0.5) and float(Pp) == pytest.approx(a * a * 2 + q)
    xu, Pu = kf.update(1.0, 2.0, 3.0, 0.5, np.zeros(0), 1.0)
    K = 2.0 / (2.0 + r)
    assert float(xu) == pytest.approx(1.0 + K * (3.0 - 1.0 - d * 0.5), rel=1e-12)
    assert float(Pu) == pytest.approx(2.0 * r / (2.0 + r), rel=1e-12)
    Pn = kf.cov_step(2.0, np.zeros(0), 1.0)
    assert float(Pn) == pytest.approx(a * a * 2.0 * r / (2.0 + r) + q, rel=1e-12)


def test_two_measurements_processed_in_turn_equal_the_batch_update():
    """Two scalar fixes of one state: P⁺ = 1/(1/P + 1/r1 + 1/r2) and the weighted mean (by hand)."""
    kf = est.discrete_kalman_filter([[1.0]], np.zeros((1, 0)), [[1.0], [1.0]], [[0.0]], [0.5, 2.0])
    xu, Pu = kf.update(0.0, 1.0, np.array([1.0, 3.0]), np.zeros(0), np.zeros(0),
                       np.array([1.0, 1.0]))
    Pb = 1 / (1 / 1.0 + 1 / 0.5 + 1 / 2.0)
    assert float(Pu) == pytest.approx(Pb, rel=1e-12)
    assert float(xu) == pytest.approx(Pb * (0.0 / 1.0 + 1.0 / 0.5 + 3.0 / 2.0), rel=1e-12)
    # the second one masked: only the first counts
    xu, Pu = kf.update(0.0, 1.0, np.array([1.0, 3.0]), np.zeros(0), np.zeros(0),
                       np.array([1.0, 0.0]))
    assert float(Pu) == pytest.approx(1 / (1 + 2.0), rel=1e-12)
    assert float(xu) == pytest.approx(2.0 / 3.0, rel=1e-12)


def test_filter_parameters_tiled_and_refusals():
    ltv = est.ltv_matrices(_tracker(), ["a_m"], ["w"], ["e"])
    kf = est.ltv_kalman_filter(ltv, 0.1, [[0.01]], [0.2])
    assert kf.h == 0.1 and kf.npar == 2
    z, u = np.array([[1.0], [1.2]]), np.array([[0.1], [0.0]])
    one = kf.filter(z, [0.0, 0.0], np.eye(2), u=u, p=[0.5, 4.0])
    two = kf.filter(z, [0.0, 0.0], np.eye(2), u=u, p=[[0.5, 4.0], [0.5, 4.0]])
    np.testing.assert_array_equal(one["x_post"], two["x_post"])
    other = kf.filter(z, [0.0, 0.0], np.eye(2), u=u, p=[[0.5, 4.0], [0.5, 1.0]])
    assert not np.allclose(other["x_prior"][2], one["x_prior"][2])
    # first update by hand: z − C x − D u = 1 − 0 − 2·0.1, K = P Cᵀ/(C P Cᵀ + r) = (1, 0)/1.2
    np.testing.assert_allclose(one["x_post"][0], [0.8 / 1.2, 0.0], rtol=1e-12)
    with pytest.raises(ParameterError, match="'z': must have 1 columns"):
        kf.filter(np.ones((2, 2)), [0.0, 0.0], np.eye(2))
    with pytest.raises(ParameterError, match="'P0': must be a 2x2 matrix"):
        kf.filter(z, [0.0, 0.0], np.eye(3))
    with pytest.raises(ParameterError, match="'P0': must be a finite symmetric matrix"):
        kf.filter(z, [0.0, 0.0], [[1.0, 0.1], [0.0, 1.0]])
    with pytest.raises(ParameterError, match="'P0': must be a finite symmetric matrix"):
        kf.filter(z, [0.0, 0.0], [[1.0, 0.0], [0.0, np.nan]])
    with pytest.raises(ParameterError, match="'P0': must be positive semidefinite"):
        kf.filter(z, [0.0, 0.0], np.diag([1.0, -1e-3]))
    kf.filter(z, [0.0, 0.0], np.diag([1.0, 0.0]))          # PSD is enough
    with pytest.raises(ParameterError, match="'R': must have 1 variances"):
        est.ltv_kalman_filter(ltv, 0.1, [[0.01]], [0.2, 0.3])
    with pytest.raises(ParameterError, match="'Qc': must be a 1x1"):
        est.ltv_kalman_filter(ltv, 0.1, np.eye(2), [0.2])
    with pytest.raises(ParameterError, match="'update'"):
        est.ltv_kalman_filter(ltv, 0.1, [[0.01]], [0.2], update="square-root")
    with pytest.raises(ParameterError, match="'R': measurement variances must be finite"):
        est.discrete_kalman_filter(np.eye(1), np.zeros((1, 0)), np.eye(1), np.eye(1), [np.inf])
    with pytest.raises(ParameterError, match="'R': must have 2 variances"):
        est.discrete_kalman_filter(np.eye(1), np.zeros((1, 0)), [[1.0], [1.0]], np.eye(1), [1.0])
    with pytest.raises(ParameterError, match="'D': must be 1x1"):
        est.discrete_kalman_filter(np.eye(1), [[1.0]], np.eye(1), np.eye(1), [1.0], D=[[1.0, 2.0]])


def test_nees_and_ldl_of_a_2x2_by_hand():
    P = ca.DM([[4.0, 2.0], [2.0, 3.0]])
    L, d = est.ldl_pivots(P)
    assert float(d[0]) == 4.0 and float(d[1]) == pytest.approx(3.0 - 2.0 * 2.0 / 4.0)
    assert float(L[1][0]) == 0.5 and L[0][0] == 1 and L[1][1] == 1
    e = [1.0, 2.0]
    # eᵀ P⁻¹ e with P⁻¹ = [[3, −2], [−2, 4]]/8: (3 − 8 + 16)/8
    assert float(est.nees(e, P)) == pytest.approx(11 / 8, rel=1e-14)


def test_ud_factor_of_a_2x2_by_hand_and_its_check():
    P = ca.SX(ca.DM([[4.0, 2.0], [2.0, 3.0]]))
    U, d, ok = est.ud_factor(P, with_check=True)
    # d2 = 3, U12 = 2/3, d1 = 4 − (2/3)²·3 = 8/3
    f = ca.Function("f", [], [U, ca.vertcat(*d), ok])
    Uv, dv, okv = (np.array(v) for v in f.call([]))
    np.testing.assert_allclose(Uv, [[1.0, 2 / 3], [0.0, 1.0]], rtol=1e-14)
    np.testing.assert_allclose(dv.ravel(), [8 / 3, 3.0], rtol=1e-14)
    assert okv.item() == 1.0

    def ev(e):
        return np.array(ca.Function("g", [], [e]).call([])[0]).item()

    _, d2, ok2 = est.ud_factor(ca.SX(ca.DM([[-1.0, 0.0], [0.0, 1.0]])), with_check=True)
    assert ev(ok2) == 0.0
    assert ev(d2[0]) == 0.0      # clamped to 0
    _, _, ok3 = est.ud_factor(ca.SX(ca.DM([[1.0, 0.0], [0.0, -1e-12]])), with_check=True)
    assert ev(ok3) == 1.0         # rounding, not a fault
    assert len(est.ud_factor(P)) == 2


def test_gramian_of_a_scalar_and_refusal():
    """ẋ = −a x, z = x: W = (1 − e^{−2aT})/(2a)."""
    t = ca.SX.sym("t")
    a = 0.5
    Af = ca.Function("A", [t], [ca.DM([[-a]])])
    Cf = ca.Function("C", [t], [ca.DM([[1.0]])])
    W = est.observability_gramian(Af, Cf, 1.0, 3.0, steps=400)
    assert W[0, 0] == pytest.approx((1 - np.exp(-2 * a * 2.0)) / (2 * a), rel=1e-10)
    # C(t) = t: W = ∫_{t0}^{t1} t² e^{−2a(t − t0)} dt, by scipy quadrature
    from scipy.integrate import quad
    Ct = ca.Function("C", [t], [ca.reshape(t, 1, 1)])
    W2 = est.observability_gramian(Af, Ct, 1.0, 3.0, steps=400)
    ref = quad(lambda s: s * s * np.exp(-2 * a * (s - 1.0)), 1.0, 3.0)[0]
    assert W2[0, 0] == pytest.approx(ref, rel=1e-9)
    with pytest.raises(ParameterError, match="'t1': must be > t0"):
        est.observability_gramian(Af, Cf, 1.0, 1.0)


def test_luenberger_observers_by_hand():
    m = _tracker()
    L = np.array([[2.0], [0.5]])
    obs = est.luenberger(m, L, noise=["w", "e"])
    # p̂̇ = v̂ + c a + 2 (z − p̂ − 2a), v̂̇ = −v̂/τ + 0.5 (z − p̂ − 2a), at c = 0.5, τ = 4
    out = np.array(obs([1.0, 2.0], [0.4], [3.0], [0.5, 4.0])).ravel()
    innov = 3.0 - 1.0 - 0.8
    np.testing.assert_allclose(out, [2.0 + 0.2 + 2.0 * innov, -0.5 + 0.5 * innov], rtol=1e-14)
    with pytest.raises(ParameterError, match="'L': must be 2x1"):
        est.luenberger(m, np.ones((1, 2)), noise=["w", "e"])
    Ae, dep = est.error_dynamics(m, L, noise=["w", "e"])
    f = ca.Function("ae", [m.p], [Ae])
    np.testing.assert_allclose(np.array(f([0.5, 4.0])), [[-2.0, 1.0], [-0.5, -0.25]])
    assert dep is True                        # τ enters A
    # the sampled step without a fix (mask 0) is the RK4 dead-reckoning alone
    st = est.sampled_observer_step(m, L, 0.1, 1.0, noise=["w", "e"])
    xn = np.array(st([1.0, 2.0], [0.0], [3.0], [0.5, 4.0], 0.0)).ravel()
    # ṗ = v, v̇ = −v/4: v(h) = 2 e^{−h/4}, p(h) = 1 + 8 (1 − e^{−h/4}); RK4 error O(h⁵)
    np.testing.assert_allclose(xn, [1 + 8 * (1 - np.exp(-0.025)), 2 * np.exp(-0.025)], rtol=1e-9)


def test_luenberger_model_ports_gains_and_refusals():
    m = _tracker()
    o = est.luenberger_model(m, [[2.0], [0.5]], noise=["w", "e"])
    assert o.name == "trk_observer"
    assert o.state_names == ["p_hat", "v_hat"]
    assert o.input_names == ["a_m", "z"]
    assert o.param_names == ["c", "tau", "L_p_z", "L_v_z"]
    assert [p.default for p in o.params] == [0.5, 4.0, 2.0, 0.5]
    xd = o.xdot({"p_hat": 1.0, "v_hat": 2.0}, {"a_m": 0.4, "z": 3.0})
    innov = 3.0 - 1.0 - 0.8
    np.testing.assert_allclose(xd, [2.0 + 0.2 + 2.0 * innov, -0.5 + 0.5 * innov], rtol=1e-14)
    with pytest.raises(ParameterError, match="'L': must be 2x1"):
        est.luenberger_model(m, [[2.0, 1.0]], noise=["w", "e"])
    with pytest.raises(ParameterError, match="'noise': 'q' is not an input"):
        est.luenberger_model(m, [[2.0], [0.5]], noise=["q"])
    with pytest.raises(ParameterError, match="'outputs': 'y' is not an output"):
        est.luenberger_model(m, [[2.0], [0.5]], noise=["w", "e"], outputs=["y"])
    with pytest.raises(ParameterError, match="'states': 'q' is not a state"):
        est.luenberger_model(m, [[2.0]], noise=["w", "e"], states=["q"])
    with pytest.raises(ParameterError, match="'suffix': estimate 'p' clashes|'suffix'"):
        est.luenberger_model(m, [[2.0], [0.5]], noise=["w", "e"], suffix="")
    m2 = Model("quiet")
    m2.set_dynamics(x=-m2.state("x"))
    with pytest.raises(ParameterError, match="'outputs': model 'quiet' has no outputs"):
        est.luenberger_model(m2, [[1.0]])
    # a single noise name as a string
    o2 = est.luenberger_model(m, [[2.0], [0.5]], noise="w", name="obs2")
    assert o2.name == "obs2" and o2.input_names == ["a_m", "e", "z"]


def test_kalman_observer_gain_by_hand_and_refusals():
    """ṗ = v, v̇ = w (QN = q), z = p + e (RN = r): L = [√(2√(q/r)), √(q/r)] (by hand)."""
    m = Model("di")
    p, v = m.state("p"), m.state("v")
    w = m.input("w")
    m.set_dynamics(p=v, v=w)
    m.output("z", p)
    q, r = 4.0, 0.25
    o = est.kalman_observer(m, [[q]], [[r]], noise="w")
    g = {pp.name: pp.default for pp in o.params}
    assert g["L_p_z"] == pytest.approx(np.sqrt(2 * np.sqrt(q / r)), rel=1e-10)
    assert g["L_v_z"] == pytest.approx(np.sqrt(q / r), rel=1e-10)
    assert o.name == "di_kalman"
    with pytest.raises(ParameterError, match="'noise': a Kalman filter needs at least one"):
        est.kalman_observer(m, [[q]], [[r]], noise=[])


def test_kalman_filter_model_and_start_refusals():
    m = _tracker()
    kfm = est.kalman_filter_model(m, [[0.01]], np.diag([0.2]), noise=["w"], outputs=["z"])
    assert kfm.state_names == ["p_hat", "v_hat", "P_p_p", "P_p_v", "P_v_v"]
    s0 = est.kalman_start(m, {"p": 1.0, "v": 2.0}, [[1.0, 0.1], [0.1, 2.0]])
    assert s0 == {"p_hat": 1.0, "v_hat": 2.0, "P_p_p": 1.0, "P_p_v": 0.1, "P_v_v": 2.0}
    with pytest.raises(ParameterError, match="'P0': must be a 2x2"):
        est.kalman_start(m, {"p": 1.0, "v": 2.0}, np.eye(3))
    with pytest.raises(ParameterError, match="'R': must have 1 variances"):
        est.kalman_filter_model(m, [[0.01]], [0.2, 0.3], noise=["w"])
    with pytest.raises(ParameterError, match="'R': measurement variances must be finite and > 0"):
        est.kalman_filter_model(m, [[0.01]], [0.0], noise=["w"])
    with pytest.raises(ParameterError, match="'Qc': must be a 2x2"):
        est.kalman_filter_model(m, [[0.01]], [0.2], noise=["w", "e"])


def test_ud_factor_gives_a_zero_pivot_a_zero_column():
    """P = [[1, 0], [0, 0]] (singular): d = (1, 0) and, as documented, the column of U over the
    zero pivot is zero (U = I), not an arbitrary entry."""
    U, d = est.ud_factor(ca.SX(ca.DM([[1.0, 0.0], [0.0, 0.0]])))
    Uv, dv = (np.array(v) for v in ca.Function("f", [], [U, ca.vertcat(*d)]).call([]))
    np.testing.assert_array_equal(Uv, np.eye(2))
    np.testing.assert_array_equal(dv.ravel(), [1.0, 0.0])


# -- gamma_p, chi2_quantile and the Gramian's cached segments (round 22) -------------------------

def test_gamma_p_against_scipy_closed_forms_and_its_refusals():
    """P(a, x) against scipy.special.gammainc; P(1, x) = 1 − e^{−x}, P(3, x) = 1 − e^{−x}(1 + x
    + x²/2) (Abramowitz & Stegun 6.5.13); a probability never exceeds 1."""
    from scipy.special import gammainc

    for a in (0.5, 1.0, 2.5, 7.0, 45.0):
        for x in (1e-6, 0.3, 1.0, 0.5 * a, a, 2 * a, 4 * a + 3):
            assert est.gamma_p(a, x) == pytest.approx(gammainc(a, x), rel=1e-13, abs=a * 2e-15)
    for x in (1e-8, 0.05, 2.0, 9.0, 30.0):
        assert est.gamma_p(1, x) == pytest.approx(-np.expm1(-x), rel=1e-14, abs=1e-16)
        assert est.gamma_p(3, x) == pytest.approx(1 - np.exp(-x) * (1 + x + x * x / 2),
                                                  rel=1e-12, abs=1e-15)
    # far in the tail the series' prefactor rounds above 1: P is clamped to 1
    for a, x in ((0.5, 31.5), (0.5, 32.175), (1.0, 40.0), (3.0, 60.0)):
        assert est.gamma_p(a, x) <= 1.0 and est.gamma_p(a, x) == pytest.approx(1.0, abs=1e-15)
    assert est.gamma_p(2.0, 0.0) == 0.0 and est.gamma_p(0.5, 0) == 0.0
    assert type(est.gamma_p(2, 1)) is float
    for a, x in ((0.0, 1.0), (-1.0, 1.0), (1.0, -1e-300), (1.0, -1.0), (1.0, np.inf),
                 (1.0, np.nan), (np.nan, 1.0)):
        with pytest.raises(ParameterError, match="'x': must be finite and >= 0"):
            est.gamma_p(a, x)


def _capture_cached(monkeypatch):
    """Replace the result cache by a recorder: (kind, key, compute, check) of the last call."""
    from gnc_sym import resultcache

    seen = {}

    def fake(kind, key, compute, check):
        seen.update(kind=kind, key=key, compute=compute, check=check)
        return compute()

    monkeypatch.setattr(resultcache, "cached", fake)
    return seen


def test_chi2_quantile_against_scipy_its_refusals_and_its_check(monkeypatch, result_cache_on):
    from scipy.stats import chi2

    for q in (0.025, 0.5, 0.975):
        for k in (1, 2, 3, 90):
            x = est.chi2_quantile(q, k)
            assert type(x) is float and x == pytest.approx(chi2.ppf(q, k), rel=1e-14)
    # chi-square with 2 dof is exponential with mean 2: F⁻¹(q) = −2 ln(1 − q) (by hand)
    assert est.chi2_quantile(0.3, 2) == pytest.approx(-2 * np.log(0.7), rel=1e-14)
    for q in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ParameterError, match="'q': must be in \\(0, 1\\)"):
            est.chi2_quantile(q, 3)
    for k in (0, -2):
        with pytest.raises(ParameterError, match="'dof': must be > 0"):
            est.chi2_quantile(0.5, k)
    est.chi2_quantile(0.975, 90)                       # not cached unless asked
    assert not list((result_cache_on / "results").glob("estimation.chi2_quantile_*"))
    seen = _capture_cached(monkeypatch)
    # the check of a stored value: |P(k/2, x/2) − q| <= 2e-15 (k/2 + 10); the CDF moves by
    # f(x) dx, so x off by c · tol / f(x) is accepted for c < 1 and refused for c > 1
    # (gamma_p's own error at these points is under 5 % of tol: measured against the quantile)
    for q, k, lo, hi in ((0.3, 2, 0.95, 1.05), (0.025, 20, 0.9, 1.1), (0.025, 12, 0.9, 1.1),
                         (0.025, 1, 0.5, 2.0), (0.975, 3, 0.5, 2.0)):
        x = est.chi2_quantile(q, k, cache=True)
        assert seen["kind"] == "estimation.chi2_quantile" and seen["key"] == {"q": q, "dof": k}
        check, tol = seen["check"], 2e-15 * (k / 2 + 10)
        assert check(x) and check(float(chi2.ppf(q, k)))
        dx = tol / chi2.pdf(x, k)
        for c, ok in ((lo, True), (hi, False)):
            assert check(float(x + c * dx)) is ok and check(float(x - c * dx)) is ok, (q, k, c)
        assert not check(-x) and not check(0.0)
        assert not check(np.float64(x)) and not check([x])     # a stored float, nothing else
    x = est.chi2_quantile(0.975, 90, cache=True)
    assert seen["check"](x) and not seen["check"](x * (1 + 1e-11))


def test_gramian_cached_in_segments_and_each_rule_of_their_check(monkeypatch):
    """ẋ = [[0, 1], [0, 0]] x, z = x₁: W(0, T) = [[T, T²/2], [T²/2, T³/3]] by hand; with cache=True
    the fold is flown in the largest number of equal segments up to 12 (60 steps: 12, 77: 11,
    26: 2, 13: 1), the states at their ends kept; the check re-flies the last segment and one
    drawn at random."""
    t = ca.SX.sym("t")
    A = ca.Function("A", [t], [ca.DM([[0.0, 1.0], [0.0, 0.0]]) + 0 * t])
    C = ca.Function("C", [t], [ca.DM([[1.0, 0.0]]) + 0 * t])
    T = 3.0
    want = np.array([[T, T ** 2 / 2], [T ** 2 / 2, T ** 3 / 3]])
    seen = _capture_cached(monkeypatch)
    drawn = []

    class Rng:                                         # the "random" segment, chosen by the test
        def integers(self, n):
            drawn.append(n)
            return pick

    monkeypatch.setattr(est.np.random, "default_rng", lambda: Rng())
    for steps, segments in ((60, 12), (77, 11), (26, 2), (13, 1)):
        W = est.observability_gramian(A, C, 0.0, T, steps=steps, cache=True)
        np.testing.assert_allclose(W, want, rtol=1e-12)
        assert seen["kind"] == "estimation.observability_gramian"
        assert seen["key"]["steps"] == steps and seen["key"]["t1"] == T
        ends = seen["compute"]()
        assert ends.shape == (segments + 1, 1 + 2 * 4)
        np.testing.assert_array_equal(ends[0], [0.0, 1, 0, 0, 1, 0, 0, 0, 0])
        np.testing.assert_allclose(ends[:, 0], np.linspace(0.0, T, segments + 1), rtol=1e-13)
        np.testing.assert_allclose(ends[-1, 5:].reshape(2, 2, order="F"), want, rtol=1e-12)
        check = seen["check"]
        pick = 0
        assert check(ends) and drawn[-1] == segments
        assert not check(ends[:-1]) and not check(np.vstack([ends, ends[-1:]]))
        assert not check(ends[:, :-1])
        first = ends.copy()
        first[0, 1] = 1.0 + 1e-15
        assert not check(first)
        last = ends.copy()
        last[-1, -1] *= 1 + 1e-12
        assert not check(last)
        if segments > 2:
            mid = ends.copy()
            mid[3, 5] *= 1 + 1e-12           # the end of segment 3, the start of segment 4
            for pick in (2, 3):
                assert not check(mid), pick
    # without the cache: one fold, the same bits
    W1 = est.observability_gramian(A, C, 0.0, T, steps=60)
    assert W1.tobytes() == est.observability_gramian(A, C, 0.0, T, steps=60, cache=True).tobytes()


def test_gramian_of_a_three_state_chain_and_the_backend_it_compiles_for(monkeypatch):
    """ẋ₁ = x₂, ẋ₂ = x₃, z = x₁: CΦ(t) = [1, t, t²/2], so W(0, T)ᵢⱼ = T^{i+j+1} / ((i+j+1) cᵢ cⱼ),
    c = (1, 1, 2) (by hand; the n = 3 case tells n² from nⁿ, equal at n = 1, 2). Only
    ``backend="c"`` compiles the fold."""
    from gnc_sym import codegen

    t = ca.SX.sym("t")
    A = ca.Function("A", [t], [ca.DM([[0.0, 1, 0], [0, 0, 1], [0, 0, 0]]) + 0 * t])
    C = ca.Function("C", [t], [ca.DM([[1.0, 0, 0]]) + 0 * t])
    T, c = 2.0, (1.0, 1.0, 2.0)
    want = np.array([[T ** (i + j + 1) / ((i + j + 1) * c[i] * c[j]) for j in range(3)]
                     for i in range(3)])
    compiled = []
    monkeypatch.setattr(codegen, "compile_function", lambda f: compiled.append(f) or f)
    W = est.observability_gramian(A, C, 0.0, T, steps=400)
    np.testing.assert_allclose(W, want, rtol=1e-9)
    assert compiled == []
    Wc = est.observability_gramian(A, C, 0.0, T, steps=400, backend="c")
    assert len(compiled) == 1 and Wc.tobytes() == W.tobytes()


# -- round 23: two outputs, a subset of states, an impulse of another area, the tolerances -------

def _pair():
    """ȧ = −0.2 a + b + u + w, ḃ = −0.5 b + 0.3 w; y1 = a + b + 0.5 u, y2 = a − 2 b."""
    m = Model("pair")
    a, b = m.state("a"), m.state("b")
    u, w = m.input("u"), m.input("w")
    m.set_dynamics(a=-0.2 * a + b + u + w, b=-0.5 * b + 0.3 * w)
    m.output("y1", a + b + 0.5 * u)
    m.output("y2", a - 2 * b)
    return m


A_PAIR = np.array([[-0.2, 1.0], [0.0, -0.5]])
G_PAIR = np.array([[1.0], [0.3]])
H_PAIR = np.array([[1.0, 1.0], [1.0, -2.0]])


def test_kalman_filter_model_of_two_outputs_against_the_information_form():
    """The update at the start of a step against the batch information form (numpy, not the
    sequential Joseph form): P⁺ = (P⁻¹ + HᵀR⁻¹H)⁻¹, x̂⁺ = P⁺(P⁻¹x̂ + HᵀR⁻¹(z − D u)); the
    dynamics of x̂ and of P's upper triangle against A x̂ + B u and A P + P Aᵀ + G Q Gᵀ. R given
    as a diagonal matrix or as its diagonal: the same filter."""
    m, q, R = _pair(), 0.7, np.diag([0.3, 0.5])
    kf = est.kalman_filter_model(m, [[q]], R, noise=["w"])
    assert kf.state_names == ["a_hat", "b_hat", "P_a_a", "P_a_b", "P_b_b"]
    assert kf.input_names == ["u", "y1", "y2"]
    x, P, u, z = np.array([0.4, -1.1]), np.array([[2.0, 0.3], [0.3, 0.8]]), 0.6, [1.5, 0.2]
    s = est.kalman_start(m, {"a": x[0], "b": x[1]}, P)
    inp = {"u": u, "y1": z[0], "y2": z[1]}
    xdot = kf.xdot(s, inp)
    Pd = A_PAIR @ P + P @ A_PAIR.T + q * G_PAIR @ G_PAIR.T
    np.testing.assert_allclose(xdot, [*(A_PAIR @ x + [u, 0.0]), Pd[0, 0], Pd[0, 1], Pd[1, 1]],
                               rtol=1e-13, atol=1e-15)
    syms = [kf.sym(k) for k in kf.state_names + kf.input_names]
    g = ca.Function("g", [ca.vertcat(*syms), kf.p],
                    [ca.vertcat(*[kf.updates[k] for k in kf.state_names])])
    out = np.array(g([*s.values(), *inp.values()], kf.param_values())).ravel()
    Ri = np.linalg.inv(R)
    Pp = np.linalg.inv(np.linalg.inv(P) + H_PAIR.T @ Ri @ H_PAIR)
    xp = Pp @ (np.linalg.solve(P, x) + H_PAIR.T @ Ri @ (np.array(z) - [0.5 * u, 0.0]))
    np.testing.assert_allclose(out, [*xp, Pp[0, 0], Pp[0, 1], Pp[1, 1]], rtol=1e-12)
    kf1 = est.kalman_filter_model(m, [[q]], [0.3, 0.5], noise=["w"])
    out1 = np.array(ca.Function("g1", [ca.vertcat(*[kf1.sym(k) for k in kf1.state_names
                                                     + kf1.input_names]), kf1.p],
                                [ca.vertcat(*[kf1.updates[k] for k in kf1.state_names])])(
        [*s.values(), *inp.values()], kf1.param_values())).ravel()
    np.testing.assert_allclose(out1, out, rtol=1e-14)
    with pytest.raises(ParameterError, match=r"'R': must have 2 variances \(outputs"):
        est.kalman_filter_model(m, [[q]], [0.3], noise=["w"])


def test_observers_of_a_subset_of_states():
    """ẋ₁ = −x₁ + u + w, ẋ₂ = x₁ (x₂ feeds nothing), y = 2 x₁: an observer of x₁ alone.
    Luenberger: x̂̇₁ = −x̂₁ + u + ℓ (y − 2 x̂₁). Kalman (a = −1, c = 2, QN = q, RN = r): P solves
    2aP − c²P²/r + q = 0, P = r (a + √(a² + c²q/r)) / c², L = c P / r (by hand)."""
    m = Model("sub")
    x1, x2 = m.state("x1"), m.state("x2")
    u, w = m.input("u"), m.input("w")
    m.set_dynamics(x1=-x1 + u + w, x2=x1)
    m.output("y", 2 * x1)
    o = est.luenberger_model(m, [[0.5]], noise=["w"], states=["x1"])
    assert o.state_names == ["x1_hat"] and o.param_names == ["L_x1_y"]
    assert o.xdot({"x1_hat": 0.3}, {"u": 0.2, "y": 1.0})[0] == pytest.approx(
        -0.3 + 0.2 + 0.5 * (1.0 - 0.6), rel=1e-14)
    q, r, a, c = 3.0, 0.2, -1.0, 2.0
    k = est.kalman_observer(m, [[q]], [[r]], noise="w", states=["x1"])
    P = r * (a + np.sqrt(a * a + c * c * q / r)) / (c * c)
    assert k.state_names == ["x1_hat"]
    assert k.params[0].default == pytest.approx(c * P / r, rel=1e-12)


def test_sampled_observer_step_applies_an_impulse_of_area_T_fix():
    """ṗ = v, v̇ = a, y = p: at a fix x̂⁺ = x̂ + T_fix L (y − p̂), then RK4 of the double
    integrator (exact for a polynomial of degree 2): p + h v + h²a/2, v + h a."""
    m = Model("dbl")
    p, v = m.state("p"), m.state("v")
    a = m.input("a")
    m.set_dynamics(p=v, v=a)
    m.output("y", p)
    L, h, T_fix = np.array([[1.2], [0.36]]), 0.1, 0.5
    st = est.sampled_observer_step(m, L, h, T_fix)
    x, acc, y = np.array([1.0, 2.0]), 0.4, 3.0
    xc = x + T_fix * L.ravel() * (y - x[0])
    for mask, xs in ((1.0, xc), (0.0, x)):
        xn = np.array(st(x, [acc], [y], np.zeros(0), mask)).ravel()
        np.testing.assert_allclose(xn, [xs[0] + h * xs[1] + h * h * acc / 2, xs[1] + h * acc],
                                   rtol=1e-14)


def test_covariance_rules_tolerances_on_both_sides():
    """Symmetry and semidefiniteness of a covariance within 1e-12 · max(1, max|P|): just inside
    is accepted, just outside refused, also at scale 0.1 (where the max(1, ·) holds)."""
    m = _tracker()
    start = lambda P: est.kalman_start(m, {"p": 0.0, "v": 0.0}, P)  # noqa: E731
    start([[1.0, 0.5e-12], [0.0, 1.0]])
    with pytest.raises(ParameterError, match="'P0': must be a finite symmetric matrix"):
        start([[1.0, 1.5e-12], [0.0, 1.0]])
    start([[0.1, 0.5e-12], [0.0, 0.1]])
    start(np.diag([1.0, -0.5e-12]))
    with pytest.raises(ParameterError, match="'P0': must be positive semidefinite"):
        start(np.diag([1.0, -1.5e-12]))
    start(np.diag([0.1, -0.5e-12]))
    with pytest.raises(ParameterError, match="'P0': must be a finite symmetric matrix"):
        start([[np.inf, 0.0], [0.0, 1.0]])


def test_linearity_refusals_name_the_function_and_the_matrix():
    m = Model("cube")
    x = m.state("x")
    u = m.input("u")
    m.set_dynamics(x=-x ** 3 + u)
    m.output("y", x)
    with pytest.raises(DesignError, match=r"ltv_matrices: A of 'cube' depends on the states"):
        est.ltv_matrices(m, ["u"], [])
    with pytest.raises(DesignError, match="error_dynamics: the model is not linear in its states"):
        est.error_dynamics(m, [[1.0]])


def test_covariance_asymmetry_exactly_at_the_bound_is_accepted():
    """The rule is |P − Pᵀ| <= 1e-12 · max(1, max|P|) (within, not below): an asymmetry of
    exactly 1e-12 on a unit covariance (both sides exact binary numbers) is accepted."""
    s = est.kalman_start(_tracker(), {"p": 0.0, "v": 0.0}, [[1.0, 1e-12], [0.0, 1.0]])
    assert s["P_p_v"] == 1e-12


def test_an_observer_of_no_states_is_refused_by_the_dependence_rule():
    """states=[] for a model without inputs or parameters: nothing to substitute but the
    measurement still reads x, so the refusal names it (not a CasADi sparsity error)."""
    m = Model("bare")
    x = m.state("x")
    m.set_dynamics(x=-x)
    m.output("y", x)
    with pytest.raises(ParameterError, match=r"'states': the dynamics or measurements of \[\] "
                                             r"depend on 'x', which is not estimated"):
        est.luenberger_model(m, np.zeros((0, 1)), states=[])


def test_ldl_pivots_keep_a_unit_diagonal_at_a_zero_pivot():
    """P = [[4, 2], [2, 1]] (singular, PSD): d = (4, 1 − 0.5²·4) = (4, 0), L₂₁ = 0.5 by hand;
    L stays unit lower triangular (its diagonal is 1, not the 0/0 of the pivot's quotient)."""
    L, d = est.ldl_pivots(ca.DM([[4.0, 2.0], [2.0, 1.0]]))
    assert float(d[0]) == 4.0 and float(d[1]) == 0.0
    assert float(L[1][0]) == 0.5
    assert float(L[0][0]) == 1.0 and float(L[1][1]) == 1.0


def test_luenberger_and_error_dynamics_of_one_output_of_two():
    """The pair's second output alone, y2 = a − 2b, ℓ = (0.4, −0.1): x̂̇ = A x̂ + (u, 0) +
    ℓ (y2 − â + 2 b̂); the error dynamics A − ℓ C₂ (by hand); no parameters: not time-varying."""
    m, ell = _pair(), np.array([[0.4], [-0.1]])
    obs = est.luenberger(m, ell, noise=["w"], outputs=["y2"])
    xh, u, y2 = np.array([0.5, -0.2]), 0.3, 1.1
    innov = y2 - (xh[0] - 2 * xh[1])
    want = A_PAIR @ xh + [u, 0.0] + ell.ravel() * innov
    np.testing.assert_allclose(np.array(obs(xh, [u], [y2], np.zeros(0))).ravel(), want,
                               rtol=1e-14)
    Ae, dep = est.error_dynamics(m, ell, noise=["w"], outputs=["y2"])
    np.testing.assert_allclose(np.array(ca.DM(Ae)), A_PAIR - ell @ [[1.0, -2.0]], rtol=1e-14)
    assert dep is False
    with pytest.raises(ParameterError, match="'L': must be 2x1"):
        est.luenberger(m, np.ones((2, 2)), noise=["w"], outputs=["y2"])


def test_discrete_kalman_filter_defaults():
    """No input (Γ empty) and no names: x0, x1, ...; D defaults to zero columns."""
    kf = est.discrete_kalman_filter(np.eye(2), [], [[1.0, 0.0]], np.eye(2), [0.5])
    assert kf.names == ["x0", "x1"] and (kf.nx, kf.nu, kf.nz, kf.npar) == (2, 0, 1, 0)
    xu, Pu = kf.update([1.0, 2.0], np.eye(2), [3.0], np.zeros(0), np.zeros(0), [1.0])
    # K = P hᵀ/(h P hᵀ + r) = (1, 0)/1.5
    np.testing.assert_allclose(np.array(xu).ravel(), [1.0 + 2.0 / 1.5, 2.0], rtol=1e-14)
    np.testing.assert_allclose(np.array(Pu), [[0.5 / 1.5, 0.0], [0.0, 1.0]], rtol=1e-14)


def test_discretise_refuses_a_non_square_A():
    """A 2x3 "state matrix" was accepted at order 0 (A unused) and returned a 2x2 Φ; it is
    refused by name whatever the order."""
    for order in (0, 3):
        with pytest.raises(ParameterError, match=r"'A': must be square \(n x n\)"):
            est.discretise(np.ones((2, 3)), np.ones((2, 1)), np.ones((2, 1)), [[1.0]], 0.1, order)
