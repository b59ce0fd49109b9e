"""Mutation-driven tests of gnc_sym/linear.py (issue 24): each asserts a value worked by hand,
by scipy or python-control, never one recomputed by the code under test."""
import numpy as np
import pytest
import scipy.linalg as sla

from gnc_sym.errors import ModelError
from gnc_sym.linear import (StateSpace, augment_integral, c2d, ctrb, is_detectable,
                            is_stabilisable, obsv)

# Nomoto cross-track model: y_e' = U psi, psi' = r, r' = -r/T + K/T delta (by hand)
T, K, U = 20.0, 0.1, 5.0
A3 = np.array([[0.0, U, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1 / T]])
B3 = np.array([[0.0], [0.0], [K / T]])


def test_state_space_defaults_shapes_and_refusals():
    s = StateSpace(A3, [0.0, 0.0, K / T])        # a row for a one-column B is transposed
    assert s.B.shape == (3, 1) and s.B[2, 0] == K / T
    np.testing.assert_array_equal(s.C, np.eye(3))           # default C = I
    np.testing.assert_array_equal(s.D, np.zeros((3, 1)))
    assert (s.nx, s.nu, s.ny) == (3, 1, 3)
    assert s.state_names == ["x0", "x1", "x2"] and s.input_names == ["u0"]
    assert s.output_names == ["y0", "y1", "y2"]
    with pytest.raises(ValueError, match="A must be square"):
        StateSpace(np.ones((2, 3)), np.ones((2, 1)))
    with pytest.raises(ValueError, match="B must have 3 rows"):
        StateSpace(A3, np.ones((2, 1)))
    with pytest.raises(ValueError, match="C must have 3 columns"):
        StateSpace(A3, B3, np.ones((1, 2)))
    d = StateSpace(A3, B3, [[1, 0, 0]], [[0.5]]).as_dict()
    assert d["D"] == [[0.5]] and d["C"] == [[1.0, 0.0, 0.0]] and d["outputs"] == ["y0"]
    assert d["A"][0] == [0.0, U, 0.0] and d["B"] == [[0.0], [0.0], [K / T]]


def test_poles_ranks_and_pbh_of_the_nomoto_model():
    s = StateSpace(A3, B3, [[0, 1, 0]])            # heading only: y_e is not seen
    np.testing.assert_allclose(np.sort(s.poles().real), [-1 / T, 0.0, 0.0], atol=1e-15)
    # ctrb by hand: [B, AB, A^2 B] with AB = (0, K/T, -K/T^2), A^2 B = (U K/T, -K/T^2, K/T^3)
    b = K / T
    np.testing.assert_allclose(ctrb(A3, B3), [[0, 0, U * b], [0, b, -b / T], [b, -b / T, b / T ** 2]],
                               rtol=1e-14)
    np.testing.assert_allclose(obsv(A3, [[1, 0, 0]]), [[1, 0, 0], [0, U, 0], [0, 0, U]], rtol=1e-14)
    assert s.is_controllable() and s.is_stabilisable()
    assert not s.is_observable() and not s.is_detectable()   # y_e (eigenvalue 0) unseen
    s2 = StateSpace(A3, B3, [[1, 0, 0]])
    assert s2.is_observable() and s2.is_detectable()
    # an unreachable stable mode is stabilisable, not controllable; an unstable one neither
    assert not StateSpace(np.diag([-1.0, 1.0]), [[0.0], [1.0]]).is_controllable()
    assert StateSpace(np.diag([-1.0, 1.0]), [[0.0], [1.0]]).is_stabilisable()
    assert not is_stabilisable(np.diag([1.0, -1.0]), [[0.0], [1.0]])
    assert is_detectable(np.diag([-1.0, 1.0]), [[0.0, 1.0]])
    assert not is_detectable(np.diag([1.0, -1.0]), [[0.0, 1.0]])
    # a mode on the imaginary axis counts as unstable (Re λ >= 0), a slightly stable one not
    assert not is_stabilisable(np.diag([0.0, -1.0]), [[0.0], [1.0]])
    assert is_stabilisable(np.diag([-1e-3, -1.0]), [[0.0], [1.0]])
    # a complex pair on the axis, unreachable: [[0, w], [-w, 0]] ⊕ stable, input to the stable
    Aw = sla.block_diag([[0.0, 2.0], [-2.0, 0.0]], [[-1.0]])
    assert not is_stabilisable(Aw, [[0.0], [0.0], [1.0]])
    assert is_stabilisable(Aw, [[0.0], [1.0], [1.0]])


def test_subsystem_and_output_by_name():
    s = StateSpace(A3, B3, [[1, 0, 0], [0, 1, 0]], [[0.0], [0.2]], ["y_e", "psi", "r"], ["delta"],
                   ["y_e_m", "psi_m"], units={"psi": "rad"})
    sub = s.subsystem(["r", "psi"], outputs=["psi_m"])
    np.testing.assert_array_equal(sub.A, [[-1 / T, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(sub.B, [[K / T], [0.0]])
    np.testing.assert_array_equal(sub.C, [[0.0, 1.0]])
    np.testing.assert_array_equal(sub.D, [[0.2]])
    assert sub.state_names == ["r", "psi"] and sub.input_names == ["delta"]
    assert sub.output_names == ["psi_m"] and sub.units == {"psi": "rad"}
    with pytest.raises(ValueError, match="'v' is not a state"):
        s.subsystem(["v"])
    with pytest.raises(ValueError, match="'rudder' is not a input"):
        s.subsystem(["r"], inputs=["rudder"])
    with pytest.raises(ValueError, match="'yaw' is not a output"):
        s.subsystem(["r"], outputs=["yaw"])
    c, d = s.output("psi_m")
    np.testing.assert_array_equal(c, [0, 1, 0])
    np.testing.assert_array_equal(d, [0.2])


def test_augment_integral_blocks_units_and_refusals():
    s = StateSpace(A3, B3, [[1, 0, 0], [0, 1, 0]], state_names=["y_e", "psi", "r"],
                   input_names=["delta"], output_names=["y_e_m", "psi_m"], units={"y_e_m": "m"})
    a = augment_integral(s, ["psi_m", "y_e_m"])
    assert a.state_names == ["int_psi_m", "int_y_e_m", "y_e", "psi", "r"]
    # A_a = [[0, C_sel], [0, A]] by hand, C_sel = rows psi_m, y_e_m of C
    want = np.zeros((5, 5))
    want[0, 3] = 1.0
    want[1, 2] = 1.0
    want[2:, 2:] = A3
    np.testing.assert_array_equal(a.A, want)
    np.testing.assert_array_equal(a.B, np.vstack([[0.0], [0.0], B3]))
    np.testing.assert_array_equal(a.C, [[0, 0, 1, 0, 0], [0, 0, 0, 1, 0]])
    assert a.units == {"y_e_m": "m", "int_y_e_m": "m s"}
    assert a.input_names == ["delta"] and a.output_names == ["y_e_m", "psi_m"]
    with pytest.raises(ModelError, match="given for two outputs"):
        augment_integral(s, ["psi_m", "y_e_m"], name=["z", "z"])
    with pytest.raises(ModelError, match="must be an identifier"):
        augment_integral(s, "psi_m", name="int psi")
    with pytest.raises(ModelError, match="by name"):
        augment_integral(s, 1)
    sd = StateSpace(A3, B3, [[1, 0, 0]], [[0.3]], output_names=["y"])
    with pytest.raises(ModelError, match="no feedthrough"):
        augment_integral(sd, "y")


def test_c2d_of_a_double_integrator_by_hand():
    """ẍ = u: Φ = [[1, h], [0, 1]], Γ = [h²/2, h]; white acceleration q on the velocity gives
    Q_d = q [[h³/3, h²/2], [h²/2, h]] (Van Loan 1978; Bar-Shalom et al. 2001 §6.2.2)."""
    h, q = 0.4, 3.0
    sys = StateSpace([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], state_names=["p", "v"],
                     units={"p": "m"})
    d = c2d(sys, h)
    np.testing.assert_allclose(d.A, [[1, h], [0, 1]], rtol=1e-14)
    np.testing.assert_allclose(d.B, [[h * h / 2], [h]], rtol=1e-14)
    assert d.dt == h and d.state_names == ["p", "v"] and d.units == {"p": "m"}
    d2, Qd = c2d(sys, h, Qc=[[q]], G=[[0.0], [1.0]])
    np.testing.assert_allclose(Qd, q * np.array([[h ** 3 / 3, h ** 2 / 2], [h ** 2 / 2, h]]),
                               rtol=1e-12)
    np.testing.assert_allclose(d2.A, d.A, rtol=1e-14)
    # G defaults to I: Q_d of Qc = diag(0, q) is the same
    _, Qd_I = c2d(sys, h, Qc=np.diag([0.0, q]))
    np.testing.assert_allclose(Qd_I, Qd, rtol=1e-12)
    # an asymmetric A: ẋ = −a x with Qc: Q_d = q (1 − e^{−2ah})/(2a), Φ = e^{−ah}
    a = 0.7
    _, Qs = c2d(StateSpace([[-a, 0.0], [1.0, -2 * a]], np.zeros((2, 1))), h, Qc=np.diag([q, 0.0]))
    assert Qs[0, 0] == pytest.approx(q * (1 - np.exp(-2 * a * h)) / (2 * a), rel=1e-12)
    assert Qs[0, 1] == pytest.approx(Qs[1, 0], rel=1e-14)


def test_to_control_keeps_the_sample_time_and_names():
    control = pytest.importorskip("control")
    d = c2d(StateSpace([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], state_names=["p", "v"],
                       input_names=["a"]), 0.5)
    cs = d.to_control()
    assert cs.dt == 0.5 and cs.state_labels == ["p", "v"] and cs.input_labels == ["a"]
    assert StateSpace(A3, B3).to_control().dt == 0


def test_pbh_treats_a_mode_within_round_off_of_the_axis_as_marginal():
    # Re λ = −1e-10 >= −1e-9·max(1, |λ|): checked, and unreachable, so not stabilisable
    assert not is_stabilisable(np.diag([-1e-10, -1.0]), [[0.0], [1.0]])
    assert not is_detectable(np.diag([-1e-10, -1.0]), [[0.0, 1.0]])
    # the tolerance is relative to |λ|: λ = −1e-7 ± 1e3 j is within 1e-9·|λ| = 1e-6 of the axis,
    # so it counts as marginal and, unreachable, is refused
    Aw = np.array([[-1e-7, 1e3], [-1e3, -1e-7]])
    assert not is_stabilisable(sla.block_diag(Aw, [[-1.0]]), [[0.0], [0.0], [1.0]])


def test_c2d_record_with_noise_holds_the_van_loan_covariance():
    """ẋ = −a x + u with white noise q: the recorded Q_d is q (1 − e^{−2ah})/(2a) (by hand)."""
    from gnc_sym.derivation import Derivation

    a, h, q = 0.7, 0.3, 2.0
    d = Derivation("c2d")
    _, Qd = c2d(StateSpace([[-a]], [[1.0]]), h, Qc=[[q]], record=d)
    want = q * (1 - np.exp(-2 * a * h)) / (2 * a)
    assert Qd[0, 0] == pytest.approx(want, rel=1e-12)
    rec = next(st for st in d.steps if st.statement.startswith("Van Loan")).value
    assert np.asarray(rec)[0][0] == pytest.approx(want, rel=1e-12)
    assert d.verify() >= 4


def test_pbh_rank_scales_rows_as_well_as_columns():
    """ẋ₁ = x₁ + 1e-12 u (x₁ in a unit 1e12 times larger), ẋ₂ = −x₂ + u: the unstable mode is
    reached, only weakly in these units; rank [λI − A, B] at λ = 1 is 2 (b₁ ≠ 0, by hand)."""
    A = np.diag([1.0, -1.0])
    assert is_stabilisable(A, [[1e-12], [1.0]])
    assert is_detectable(A, [[1e-12, 1.0]])
    assert not is_stabilisable(A, [[0.0], [1.0]])


# -- expm and its numpy-only check (round 22: the verified result cache) -------------------------

def _rot(w):
    return np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]])


def test_expm_of_closed_forms_and_scipy():
    from gnc_sym.linear import expm, expm_ok

    # a rotation generator: e^{[[0, w], [−w, 0]]} = [[cos w, sin w], [−sin w, cos w]] (by hand)
    for w in (0.3, 0.7, 2.5, 40.0):
        M = np.array([[0.0, w], [-w, 0.0]])
        np.testing.assert_allclose(expm(M), _rot(w), rtol=0, atol=1e-13 * max(1, w))
        assert expm_ok(M, _rot(w))
        assert not expm_ok(M, _rot(w).T) and not expm_ok(M, _rot(-w))
    # a Jordan block: e^{[[a, b], [0, a]]} = e^a [[1, b], [0, 1]]; nilpotent: I + N exactly
    for a, b in ((-30.0, 5.0), (-3.0, 40.0), (2.0, 0.1), (0.0, 1.0)):
        M = np.array([[a, b], [0.0, a]])
        want = np.exp(a) * np.array([[1.0, b], [0.0, 1.0]])
        np.testing.assert_allclose(expm(M), want, rtol=1e-13, atol=1e-300)
        assert expm_ok(M, want), (a, b)
        assert not expm_ok(M, want * (1 + 1e-9) + 1e-9), (a, b)
    # larger norms with cancellation (scaling and squaring needed) against scipy
    rng = np.random.default_rng(3)
    for scale in (0.05, 1.0, 8.0, 30.0):
        M = scale * rng.standard_normal((4, 4)) - scale * np.eye(4)
        E = sla.expm(M)
        assert expm_ok(M, E), scale
        Ep = E.copy()
        Ep[1, 2] += 1e-9 * (1 + np.abs(E).max())
        assert not expm_ok(M, Ep), scale
    # exact zero error and rtol = 0
    assert expm_ok(np.zeros((2, 2)), np.eye(2), rtol=0.0)
    assert expm_ok(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[1.0, 1.0], [0.0, 1.0]]),
                   rtol=0.0)
    # a 0 x 0 M: its exponential is the 0 x 0 matrix
    assert expm_ok(np.zeros((0, 0)), np.zeros((0, 0)))
    # a matrix that is not square has no exponential: "no", not a numpy error
    assert expm_ok(np.zeros((2, 3)), np.zeros((2, 3))) is False
    assert expm_ok(np.zeros((1, 2)), np.ones((1, 2))) is False


def test_expm_check_at_its_tolerance_and_its_refusals():
    from gnc_sym.linear import expm_ok

    # the documented rule: entries agree to rtol (1 + max|E|), rtol = 1e-12
    for w, M, E in ((0.7, None, None), (None, np.diag([3.0, -1.0]), np.diag([np.exp(3), np.exp(-1)]))):
        if M is None:
            M, E = np.array([[0.0, w], [-w, 0.0]]), _rot(w)
        thr = 1e-12 * (1 + np.abs(E).max())
        for f, ok in ((0.8, True), (1.25, False)):
            for sgn in (1, -1):
                Ep = E.copy()
                Ep[0, 1] += sgn * f * thr
                assert expm_ok(M, Ep) is ok, (f, sgn)
        Ep = E.copy()
        Ep[0, 1] += 1.25 * thr
        assert expm_ok(M, Ep, rtol=1e-11)
    M = np.array([[0.0, 0.7], [-0.7, 0.0]])
    assert not expm_ok(np.zeros(2), np.ones(2))                 # not a matrix
    assert not expm_ok(np.zeros((1, 2, 2)), np.ones((1, 2, 2)))
    assert not expm_ok(M, _rot(0.7)[:, :1])                    # E of another shape
    assert not expm_ok(M, np.eye(3))
    bad = _rot(0.7)
    bad[0, 0] = np.nan
    assert not expm_ok(M, bad)


def test_expm_and_c2d_cache_only_when_asked(result_cache_on):
    """ẍ = u: Φ = [[1, h], [0, 1]], Γ = [h²/2, h], Q_d = q [[h³/3, h²/2], [h²/2, h]] by hand,
    through the result cache (one entry per exponential) and not by default."""
    from gnc_sym.linear import expm

    entries = lambda: sorted((result_cache_on / "results").glob("linear.expm_*.json"))  # noqa: E731
    M = np.array([[0.0, 0.7], [-0.7, 0.0]])
    np.testing.assert_allclose(expm(M), _rot(0.7), atol=1e-15)
    assert not entries()
    np.testing.assert_allclose(expm(M, cache=True), _rot(0.7), atol=1e-15)
    assert len(entries()) == 1
    h, q = 0.4, 3.0
    sys = StateSpace([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]])
    c2d(sys, h)
    c2d(sys, h, Qc=[[q]], G=[[0.0], [1.0]])
    assert len(entries()) == 1
    for _ in range(2):                                         # computed, then loaded
        d = c2d(sys, h, cache=True)
        np.testing.assert_allclose(d.A, [[1, h], [0, 1]], rtol=1e-14)
        np.testing.assert_allclose(d.B, [[h * h / 2], [h]], rtol=1e-14)
        d2, Qd = c2d(sys, h, Qc=[[q]], G=[[0.0], [1.0]], cache=True)
        np.testing.assert_allclose(d2.A, [[1, h], [0, 1]], rtol=1e-14)
        np.testing.assert_allclose(Qd, q * np.array([[h ** 3 / 3, h ** 2 / 2],
                                                     [h ** 2 / 2, h]]), rtol=1e-12)
        assert len(entries()) == 3                             # M h, Van Loan's V h


def test_c2d_of_a_triple_integrator_with_white_jerk_by_hand():
    """ẋ = [[0, 1, 0], [0, 0, 1], [0, 0, 0]] x + [0, 0, 1]ᵀ u, white jerk of intensity q:
    Φ = [[1, h, h²/2], [0, 1, h], [0, 0, 1]], Γ = [h³/6, h²/2, h], Q_d = q [[h⁵/20, h⁴/8, h³/6],
    [h⁴/8, h³/3, h²/2], [h³/6, h²/2, h]] (Bar-Shalom et al. 2001 §6.2.3). Three states: the
    Van Loan block is 2n × 2n, not 2n × 2ⁿ (equal for n = 1, 2)."""
    h, q = 0.3, 2.0
    sys = StateSpace([[0.0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0.0], [0.0], [1.0]])
    d, Qd = c2d(sys, h, Qc=[[q]], G=[[0.0], [0.0], [1.0]])
    np.testing.assert_allclose(d.A, [[1, h, h * h / 2], [0, 1, h], [0, 0, 1]], rtol=1e-14,
                               atol=1e-16)
    np.testing.assert_allclose(d.B, [[h ** 3 / 6], [h * h / 2], [h]], rtol=1e-13)
    want = q * np.array([[h ** 5 / 20, h ** 4 / 8, h ** 3 / 6], [h ** 4 / 8, h ** 3 / 3, h ** 2 / 2],
                         [h ** 3 / 6, h ** 2 / 2, h]])
    np.testing.assert_allclose(Qd, want, rtol=1e-11)


def test_pbh_scales_columns_as_well_as_rows():
    """Two inputs in units 1e12 apart: B = [[1, 1e-12], [1, 2e-12]] has det 1e-12 ≠ 0, so with
    A = 0 every mode is reached (by hand); within each row the second input's entries are 1e-12
    of the first's, so only the column scaling keeps its column from counting as zero."""
    B = np.array([[1.0, 1e-12], [1.0, 2e-12]])
    assert is_stabilisable(np.zeros((2, 2)), B)
    assert not is_stabilisable(np.zeros((2, 2)), [[1.0, 1e-12], [1.0, 1e-12]])   # rank 1
    assert is_detectable(np.zeros((2, 2)), B.T)


def test_to_control_without_python_control_says_how_to_install_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "control", None)      # `import control` raises ImportError
    with pytest.raises(ImportError, match="python-control is not installed: pip install control"):
        StateSpace(A3, B3).to_control()


def test_state_space_refuses_a_c_with_more_columns_than_states():
    with pytest.raises(ValueError, match="C must have 3 columns"):
        StateSpace(A3, B3, np.ones((1, 4)))


# -- by class of bug (round of seed 8, written from the selection's branch coverage and a reading
#    of the code, before the seed-8 sample was drawn) ----------------------------------------------

def test_only_a_single_row_is_taken_for_a_column():
    # a (1, n) row for n states is a column; a 2 x 3 B for 3 states is refused, not transposed
    assert StateSpace(np.eye(2), [1.0, 2.0]).B.tolist() == [[1.0], [2.0]]
    with pytest.raises(ValueError, match=r"^B must have 3 rows, got shape \(2, 3\)$"):
        StateSpace(A3, np.ones((2, 3)))
    # one state and a row of two: two inputs, not transposed
    s = StateSpace([[-1.0]], [[1.0, 2.0]])
    assert s.B.tolist() == [[1.0, 2.0]] and (s.nu, s.input_names) == (2, ["u0", "u1"])
    # a square B is kept as given (B[0, 1] = 2 stays there)
    assert StateSpace(np.eye(2), [[1.0, 2.0], [3.0, 4.0]]).B.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    # D given flat is shaped (outputs, inputs)
    d = StateSpace(np.eye(2), [[1.0], [0.0]], np.eye(2), [0.5, 0.25])
    assert d.D.tolist() == [[0.5], [0.25]]
    assert StateSpace(np.eye(2), np.ones((2, 3)), [[1.0, 0.0]]).D.tolist() == [[0.0, 0.0, 0.0]]


def test_ranks_of_a_three_state_chain_need_every_power():
    """x1' = x2, x2' = x3, x3' = u: ctrb = antidiagonal ones (rank 3 only with A²B); from x1 the
    chain is observable, from x3 it is not (by hand)."""
    A = np.array([[0.0, 1, 0], [0, 0, 1], [0, 0, 0]])
    s = StateSpace(A, [[0.0], [0.0], [1.0]], [[1.0, 0, 0]])
    assert ctrb(A, [[0.0], [0.0], [1.0]]).tolist() == [[0, 0, 1], [0, 1, 0], [1, 0, 0]]
    assert obsv(A, [[1.0, 0, 0]]).tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert s.is_controllable() and s.is_observable()
    s3 = StateSpace(A, [[1.0], [0.0], [0.0]], [[0.0, 0, 1]])
    assert not s3.is_controllable() and not s3.is_observable()
    assert not s3.is_stabilisable() and not s3.is_detectable()
    assert StateSpace(A, [[0.0], [0.0], [1.0]]).poles().tolist() == [0.0, 0.0, 0.0]


def test_pbh_tolerance_both_sides_of_its_boundary():
    """A mode is checked when Re λ >= −1e-9 max(1, |λ|): λ = −0.9e-9 is, −1.1e-9 is not (|λ| < 1);
    λ = −0.9e-6 ± 1e3 j is, −1.1e-6 ± 1e3 j is not (|λ| ≈ 1e3). Unreachable, checked modes make
    the pair not stabilisable."""
    B = [[0.0], [1.0]]
    assert not is_stabilisable(np.diag([-0.9e-9, -1.0]), B)
    assert is_stabilisable(np.diag([-1.1e-9, -1.0]), B)
    assert not is_detectable(np.diag([-0.9e-9, -1.0]), [[0.0, 1.0]])
    assert is_detectable(np.diag([-1.1e-9, -1.0]), [[0.0, 1.0]])
    for re, ok in ((-0.9e-6, False), (-1.1e-6, True)):
        Aw = sla.block_diag(np.array([[re, 1e3], [-1e3, re]]), [[-1.0]])
        assert is_stabilisable(Aw, [[0.0], [0.0], [1.0]]) is ok
        assert is_detectable(Aw, [[0.0, 0.0, 1.0]]) is ok
    # a reachable unstable mode and the zero system
    assert is_stabilisable([[2.0]], [[1.0]]) and not is_stabilisable([[0.0]], [[0.0]])
    assert is_stabilisable([[-2.0]], [[0.0]])


def test_subsystem_keeps_the_sample_time_and_the_given_input_order():
    s = StateSpace(np.diag([1.0, 2.0]), [[1.0, 2.0], [3.0, 4.0]], [[1.0, 0.0], [0.0, 1.0]],
                   [[0.1, 0.2], [0.3, 0.4]], ["a", "b"], ["u", "v"], ["ya", "yb"], dt=0.5)
    sub = s.subsystem(["b"], inputs=["v", "u"], outputs=["yb", "ya"])
    assert sub.B.tolist() == [[4.0, 3.0]] and sub.C.tolist() == [[1.0], [0.0]]
    assert sub.D.tolist() == [[0.4, 0.3], [0.2, 0.1]] and sub.dt == 0.5
    assert (sub.input_names, sub.output_names) == (["v", "u"], ["yb", "ya"])
    with pytest.raises(ValueError, match=r"^subsystem: 'c' is not a state \(its states: a, b\)$"):
        s.subsystem(["a", "c"])
    c, d = s.output("ya")
    assert c.tolist() == [1.0, 0.0] and d.tolist() == [0.1, 0.2]


def test_augment_integral_names_clashes_and_feedthrough_of_the_integrated_output_only():
    s = StateSpace(A3, B3, [[1, 0, 0], [0, 1, 0]], [[0.0], [0.7]],
                   state_names=["y_e", "psi", "int_y"], input_names=["delta"],
                   output_names=["y", "psi_m"], units={"y": "m", "psi_m": ""})
    # D of psi_m is not zero, but only y is integrated
    a = augment_integral(s, "y", name="zy")
    assert a.state_names == ["zy", "y_e", "psi", "int_y"] and a.units == {"y": "m", "zy": "m s",
                                                                          "psi_m": ""}
    assert a.A[0].tolist() == [0.0, 1.0, 0.0, 0.0] and a.D.tolist() == [[0.0], [0.7]]
    a2 = augment_integral(s, ("y",), name=["zz"])
    assert a2.state_names[0] == "zz"
    with pytest.raises(ModelError, match=r"integral state 'int_y' of output 'y' clashes with the "
                                         r"state 'int_y' of the system; choose another with the "
                                         r"default name \(int_<output>\); pass name="):
        augment_integral(s, "y")
    with pytest.raises(ModelError, match=r"integral state 'psi' of output 'y' clashes with the "
                                         r"state 'psi' of the system; choose another with name=$"):
        augment_integral(s, "y", name="psi")
    with pytest.raises(ModelError, match=r"^augment_integral: name= gives 2 names for 1 integrated "
                                         r"outputs \['y'\]$"):
        augment_integral(s, "y", name=["a", "b"])
    with pytest.raises(ModelError, match=r"^augment_integral: output 'yy' is not an output of the "
                                         r"system \(outputs: y, psi_m\); did you mean 'y'\?$"):
        augment_integral(s, "yy")
    with pytest.raises(ModelError, match=r"no feedthrough \(D = 0\)"):
        augment_integral(s, ["y", "psi_m"], name=["a", "b"])


def test_c2d_of_one_state_and_two_inputs_by_hand():
    """ẋ = −a x + b1 u1 + b2 u2: Φ = e^{−ah}, Γ = (1 − e^{−ah})/a [b1, b2]; noise through g:
    Q_d = g² q (1 − e^{−2ah})/(2a) (by hand)."""
    a, b1, b2, g, q, h = 0.5, 2.0, -3.0, 1.5, 0.8, 0.4
    s = StateSpace([[-a]], [[b1, b2]], [[2.0]], [[0.0, 1.0]], ["x"], ["u1", "u2"], ["y"],
                   units={"x": "m"})
    d = c2d(s, h)
    assert d.A[0, 0] == pytest.approx(np.exp(-a * h), rel=1e-14)
    np.testing.assert_allclose(d.B, [[b1 * (1 - np.exp(-a * h)) / a,
                                      b2 * (1 - np.exp(-a * h)) / a]], rtol=1e-13)
    assert d.C.tolist() == [[2.0]] and d.D.tolist() == [[0.0, 1.0]] and d.dt == h
    assert (d.state_names, d.input_names, d.output_names) == (["x"], ["u1", "u2"], ["y"])
    d2, Qd = c2d(s, h, Qc=[[q]], G=[[g]])
    assert Qd[0, 0] == pytest.approx(g * g * q * (1 - np.exp(-2 * a * h)) / (2 * a), rel=1e-12)
    np.testing.assert_allclose(d2.B, d.B, rtol=1e-14)
    assert d2.units == {"x": "m"} and d2.dt == h and d2.output_names == ["y"]


def test_c2d_noise_through_a_row_g_and_an_asymmetric_a():
    """ẋ1 = −a x1, ẋ2 = x1 − c x2 with white noise of intensity q on x1 (G given as a row [1, 0]):
    Q_d[0, 0] = q (1 − e^{−2ah})/(2a), Q_d[0, 1] = q ∫ e^{−as} (e^{−as} − e^{−cs})/(c − a) ds
    (by hand), Q_d symmetric."""
    a, c, q, h = 0.7, 1.9, 2.0, 0.5
    s = StateSpace([[-a, 0.0], [1.0, -c]], np.zeros((2, 1)))
    _, Qd = c2d(s, h, Qc=[[q]], G=[1.0, 0.0])
    i2a = (1 - np.exp(-2 * a * h)) / (2 * a)
    iac = (1 - np.exp(-(a + c) * h)) / (a + c)
    assert Qd[0, 0] == pytest.approx(q * i2a, rel=1e-12)
    assert Qd[0, 1] == pytest.approx(q * (i2a - iac) / (c - a), rel=1e-12)
    assert Qd[1, 0] == Qd[0, 1]


def test_c2d_record_without_noise_holds_phi_and_gamma():
    """ẋ = −a x + u: the recorded Φ = e^{−ah} and Γ = (1 − e^{−ah})/a (by hand)."""
    from gnc_sym.derivation import Derivation

    a, h = 0.7, 0.3
    d = Derivation("c2d")
    out = c2d(StateSpace([[-a]], [[1.0]]), h, record=d)
    assert isinstance(out, StateSpace)
    assert [st.statement.split(" ")[0] for st in d.steps] == ["Zero-order", "Gamma"]
    assert np.asarray(d.steps[0].value).tolist() == [[pytest.approx(np.exp(-a * h), rel=1e-13)]]
    assert np.asarray(d.steps[1].value).tolist() == \
        [[pytest.approx((1 - np.exp(-a * h)) / a, rel=1e-13)]]
    assert d.verify() >= 1


# -- seed-8 survivors ---------------------------------------------------------------------------

def test_expm_check_says_no_to_a_stack_of_square_matrices():
    """A (2, 2, 2) M is no matrix: "no", although the series would run on it by broadcasting
    (e^0 = I in each slice)."""
    from gnc_sym.linear import expm_ok

    stack = np.broadcast_to(np.eye(2), (2, 2, 2)).copy()
    assert expm_ok(np.zeros((2, 2, 2)), stack) is False
    assert expm_ok(np.zeros((2, 2)), np.eye(2)) is True


def test_a_row_shorter_than_the_states_is_not_turned_into_a_column():
    """B = [1, 2] for three states is refused as it was given, a 1 x 2 row."""
    with pytest.raises(ValueError, match=r"^B must have 3 rows, got shape \(1, 2\)$"):
        StateSpace(A3, [1.0, 2.0])
    with pytest.raises(ValueError, match=r"^B must have 3 rows, got shape \(1, 4\)$"):
        StateSpace(A3, [1.0, 2.0, 3.0, 4.0])


def test_expm_check_of_a_small_nilpotent_matrix_is_exact_down_to_a_subnormal_entry():
    """‖M‖₁ <= 1/2 needs no scaling: e^M = I + M exactly for M = [[0, a], [0, 0]], so at rtol = 0
    the exact exponential is accepted even for the smallest subnormal a (halving it would lose it)."""
    from gnc_sym.linear import expm_ok

    for a in (0.5, 0.3, np.nextafter(0.0, 1.0)):
        M = np.array([[0.0, a], [0.0, 0.0]])
        assert expm_ok(M, np.eye(2) + M, rtol=0.0), a
        assert not expm_ok(M, np.eye(2), rtol=0.0), a


# -- seed-9 survivors ---------------------------------------------------------------------------

def test_a_that_is_not_square_is_refused_either_way():
    with pytest.raises(ValueError, match=r"^A must be square, got shape \(3, 2\)$"):
        StateSpace(np.ones((3, 2)), np.ones((3, 1)))
    with pytest.raises(ValueError, match=r"^A must be square, got shape \(2, 3\)$"):
        StateSpace(np.ones((2, 3)), np.ones((2, 1)))


def test_a_b_with_more_rows_than_states_is_refused():
    with pytest.raises(ValueError, match=r"^B must have 3 rows, got shape \(4, 1\)$"):
        StateSpace(A3, np.ones((4, 1)))
    with pytest.raises(ValueError, match=r"^B must have 1 rows, got shape \(2, 2\)$"):
        StateSpace([[-1.0]], np.ones((2, 2)))


def test_expm_check_says_no_to_a_tall_matrix():
    from gnc_sym.linear import expm_ok

    assert expm_ok(np.zeros((3, 2)), np.zeros((3, 2))) is False
    assert expm_ok(np.ones((2, 1)), np.ones((2, 1))) is False


def test_expm_check_scales_by_the_least_power_of_two_in_the_one_norm():
    """‖M/2^s‖₁ <= 1/2 with the least s (the 1-norm the largest column sum of |M|), by hand:
    M = [[1, 1], [0, 0]] has column sums 1, 1 (row sums 2, 0): s = 1; a norm of 3 needs s = 3
    (3/8), 0.75 needs 1, 0.5 and 0.3 none, 1000 needs 11 (1000/2048)."""
    from gnc_sym.linear import _halvings

    assert _halvings(np.array([[1.0, 1.0], [0.0, 0.0]])) == 1
    assert _halvings(np.array([[1.0, 0.0], [1.0, 0.0]])) == 2      # column sum 2: 2/4
    for norm, s in ((3.0, 3), (0.75, 1), (0.5, 0), (0.3, 0), (0.0, 0), (1.0, 1), (2.0, 2),
                    (1000.0, 11), (1e300, 998)):
        assert _halvings(np.array([[0.0, norm], [0.0, 0.0]])) == s, norm
        assert _halvings(np.array([[-norm]])) == s, norm


def test_expm_check_says_no_to_an_m_that_is_not_finite():
    """e^M of an M with Inf or NaN entries is nothing the check can confirm: "no" (an infinite
    norm used to raise OverflowError in the scaling)."""
    from gnc_sym.linear import expm_ok

    for bad in (np.inf, -np.inf, np.nan):
        assert expm_ok(np.array([[bad]]), np.array([[1.0]])) is False
        assert expm_ok(np.array([[0.0, bad], [0.0, 0.0]]), np.eye(2)) is False


# -- seed-10 survivors --------------------------------------------------------------------------

def test_the_row_rule_holds_for_a_system_without_states():
    """A (1, n) row for n states is a column, also at n = 0: a 1 x 0 row is the 0 x 1 column of
    one input."""
    s = StateSpace(np.zeros((0, 0)), np.zeros((1, 0)))
    assert (s.B.shape, s.nx, s.nu, s.ny) == ((0, 1), 0, 1, 0)


def test_ctrb_of_an_a_that_is_not_square_is_refused():
    """A 1 x 2 A has no controllability matrix; the row B = [1, 2] is not made a column for it."""
    with pytest.raises(ValueError):
        ctrb([[1.0, 2.0]], [1.0, 2.0])
    assert ctrb([[0.5]], [1.0, 2.0]).tolist() == [[1.0, 2.0]]    # one state, two inputs: [B]


# -- shape refusals of ctrb, obsv, is_stabilisable, is_detectable and c2d (defects found by the
#    seed-10 helper): each rule tried on both sides, the message naming the argument --------------

def _refused(name, rule, call):
    from gnc_sym.errors import ParameterError

    with pytest.raises(ParameterError, match=rf"^parameter '{name}': {rule}$") as e:
        call()
    assert e.value.name == name


def test_ctrb_and_obsv_refuse_an_a_that_is_not_square_by_name():
    for A, shape in (([[1.0, 2.0]], r"\(1, 2\)"), (np.ones((3, 2)), r"\(3, 2\)"),
                     (np.ones((2, 3)), r"\(2, 3\)")):
        for f in (ctrb, obsv, is_stabilisable, is_detectable):
            _refused("A", rf"must be square \(n x n\), got shape {shape}", lambda: f(A, [[1.0]]))
    # square: accepted, [B, AB] and [C; CA] by hand
    assert ctrb([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]]).tolist() == [[0, 1], [1, 0]]
    assert obsv([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0]]).tolist() == [[1, 0], [0, 1]]


def test_ctrb_refuses_a_b_whose_rows_are_not_the_states_by_name():
    A = np.zeros((3, 3))
    for B, shape in ((np.ones((2, 1)), r"\(2, 1\)"), (np.ones((4, 1)), r"\(4, 1\)"),
                     ([1.0, 2.0], r"\(1, 2\)"), (np.ones((2, 3)), r"\(2, 3\)")):
        _refused("B", rf"must have 3 rows \(one per state of A\), got shape {shape}",
                 lambda: ctrb(A, B))
        _refused("B", rf"must have 3 rows \(one per state of A\), got shape {shape}",
                 lambda: is_stabilisable(A, B))
    assert ctrb(A, np.ones((3, 2))).shape == (3, 6)             # 3 rows: accepted
    assert ctrb(A, [1.0, 2.0, 3.0]).shape == (3, 3)             # the row taken as the column
    assert is_stabilisable(-np.eye(3), np.zeros((3, 1)))        # stable A: no B needed


def test_obsv_refuses_a_c_whose_columns_are_not_the_states_by_name():
    A = np.zeros((3, 3))
    for C, shape in ((np.ones((1, 2)), r"\(1, 2\)"), (np.ones((1, 4)), r"\(1, 4\)"),
                     (np.ones((2, 2)), r"\(2, 2\)"), (np.ones((3, 4)), r"\(3, 4\)")):
        _refused("C", rf"must have 3 columns \(one per state of A\), got shape {shape}",
                 lambda: obsv(A, C))
        _refused("C", rf"must have 3 columns \(one per state of A\), got shape {shape}",
                 lambda: is_detectable(A, C))
    assert obsv(A, np.ones((2, 3))).shape == (6, 3)             # 3 columns: accepted
    assert obsv(A, [1.0, 2.0, 3.0]).shape == (3, 3)
    assert is_detectable(-np.eye(3), np.zeros((1, 3)))


def test_c2d_refuses_a_g_whose_rows_are_not_the_states_by_name():
    """A 1 x 2 G for three states used to be broadcast, G Qc Gᵀ (1 x 1) filling the whole noise
    block; a G of 2 or 4 rows is refused as well, naming G and the rule."""
    s = StateSpace(np.zeros((3, 3)), np.zeros((3, 1)))
    for G, shape in (([[1.0, 2.0]], r"\(1, 2\)"), (np.ones((2, 1)), r"\(2, 1\)"),
                     (np.ones((4, 1)), r"\(4, 1\)"), (np.ones((2, 3)), r"\(2, 3\)")):
        _refused("G", rf"must have 3 rows \(one per state\), got shape {shape}",
                 lambda: c2d(s, 0.1, Qc=[[1.0]], G=G))
    # 3 rows: white noise q on the first state of ẋ = 0 gives Q_d = q h there, 0 elsewhere
    _, Qd = c2d(s, 0.1, Qc=[[2.0]], G=[[1.0], [0.0], [0.0]])
    np.testing.assert_allclose(Qd, np.diag([0.2, 0.0, 0.0]), atol=1e-15)


def test_c2d_refuses_a_qc_that_does_not_match_gs_columns_by_name():
    s = StateSpace(np.zeros((2, 2)), np.zeros((2, 1)))
    for Qc, G, shape, k in ((np.eye(2), [[1.0], [0.0]], r"\(2, 2\)", 1),       # too big
                            ([[1.0]], None, r"\(1, 1\)", 2),                    # G = I: 2 x 2
                            (np.eye(3), None, r"\(3, 3\)", 2),
                            (np.ones((2, 1)), np.eye(2), r"\(2, 1\)", 2),       # not square
                            (np.ones((1, 2)), [[1.0], [0.0]], r"\(1, 2\)", 1)):
        _refused("Qc", rf"must be square with {k} rows and columns \(one per column of G\), "
                       rf"got shape {shape}", lambda: c2d(s, 0.1, Qc=Qc, G=G))
    # matching: ẋ = 0 gives Q_d = G Qc Gᵀ h
    _, Qd = c2d(s, 0.5, Qc=np.diag([1.0, 3.0]))
    np.testing.assert_allclose(Qd, np.diag([0.5, 1.5]), atol=1e-15)
    _, Qd = c2d(s, 0.5, Qc=4.0, G=[[1.0], [1.0]])               # a scalar intensity, one column
    np.testing.assert_allclose(Qd, np.full((2, 2), 2.0), atol=1e-15)


# -- whole-module run (round 24): tests by class for the thin spots -------------------------------

def _chain(n, c=0.5):
    """The n x n nilpotent chain M = c N (N the upper shift) and e^M = Σ_k (cN)^k / k! by hand:
    entry (i, i + k) is c^k / k!, formed as the scalar recurrence t_k = t_{k-1} c / k (c a power
    of two, so each product is exact and each division rounds once, as a series must)."""
    M = np.diag(np.full(n - 1, c), 1)
    E, t = np.eye(n), 1.0
    for k in range(1, n):
        t = t * c / k
        E += np.diag(np.full(n - k, t), k)
    return M, E


def test_expm_check_sums_every_term_of_a_long_nilpotent_chain():
    """A 60 x 60 chain has 59 nonzero powers; the last, (M^59)/59! ≈ 1.3e-98 at entry (0, 59),
    is no rounding of anything (that entry of e^M is that term alone): at rtol = 0 the exact
    exponential is accepted, and one without its last term (or with it doubled) is not. A
    relative stop is what keeps the series going there (each new entry is new)."""
    from gnc_sym.linear import expm_ok

    M, E = _chain(60)
    assert E[0, 59] == pytest.approx(0.5 ** 59 / __import__("math").factorial(59), rel=1e-13)
    assert expm_ok(M, E, rtol=0.0)
    for wrong in (0.0, 2 * E[0, 59]):
        F = E.copy()
        F[0, 59] = wrong
        assert not expm_ok(M, F, rtol=0.0), wrong
    M, E = _chain(20)                       # 1e-9 > terms > 1e-18: still summed
    assert expm_ok(M, E, rtol=0.0)
    F = E.copy()
    F[0, 19] = 0.0
    assert not expm_ok(M, F, rtol=0.0)


def test_expm_check_says_no_to_an_e_of_fewer_dimensions_that_would_broadcast():
    """e^0 = [[1]]: the number 1 or the vector [1] is no 1 x 1 matrix (they would broadcast
    against it), nor is a 2 x 1 column against a 2 x 2 M."""
    from gnc_sym.linear import expm_ok

    assert expm_ok(np.zeros((1, 1)), [[1.0]]) is True
    for E in (1.0, [1.0], np.ones((1, 1, 1))):
        assert expm_ok(np.zeros((1, 1)), E) is False, E
    assert expm_ok(np.zeros((2, 2)), np.ones((2, 1))) is False
    assert expm_ok(np.zeros((2, 2)), np.ones((1, 2))) is False


def test_augment_integral_refuses_a_negative_feedthrough_too():
    """D ≠ 0 is the rule, not D > 0: y = x − 0.5 u (and a D that is −1e-300) is refused."""
    for d in (-0.5, -1e-300, 0.25):
        s = StateSpace([[-1.0]], [[1.0]], [[1.0]], [[d]], output_names=["y"])
        with pytest.raises(ModelError, match=r"no feedthrough \(D = 0\)"):
            augment_integral(s, "y")
    a = augment_integral(StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]], output_names=["y"]), "y")
    assert a.A.tolist() == [[0.0, 1.0], [0.0, -1.0]]


def test_augment_integral_refuses_fewer_names_than_outputs():
    """Two outputs integrated with one name would lose one integral state (zip stops early)."""
    s = StateSpace([[0.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], output_names=["p", "v"])
    with pytest.raises(ModelError, match=r"^augment_integral: name= gives 1 names for 2 "
                                         r"integrated outputs \['p', 'v'\]$"):
        augment_integral(s, ["p", "v"], name=["zp"])
    a = augment_integral(s, ["p", "v"], name=["zp", "zv"])
    assert a.state_names == ["zp", "zv", "x0", "x1"] and a.A[:2].tolist() == [[0, 0, 1, 0],
                                                                             [0, 0, 0, 1]]


def test_equilibrated_rank_cuts_at_1e_10_of_the_largest_singular_value_in_any_units():
    """[[1, b], [b, 1]] with b = 1 − δ has rows and columns of one norm, so the equilibration
    leaves its singular values' ratio δ / (2 − δ) (eigenvalues 1 ± b, by hand) unchanged; rows
    and columns rescaled by 1e6 and 1e-6 (units)
    change it by less than 1e-6 of itself. The cut is at 1e-10: a ratio
    of 0.9e-10 is rank 1, 1.1e-10 is rank 2 (s_max = √2 here, so a cut of 1e-10 / s_max would
    count 0.6e-10 too)."""
    from gnc_sym.linear import _equilibrated_rank

    for ratio, rank in ((0.6e-10, 1), (0.9e-10, 1), (1.1e-10, 2), (2e-10, 2), (0.0, 1),
                        (1.0, 2)):
        d = 2 * ratio / (1 + ratio)                 # δ / (2 − δ) = ratio
        M = np.array([[1.0, 1.0 - d], [1.0 - d, 1.0]])
        for L, R in ((np.eye(2), np.eye(2)), (np.diag([1e6, 1.0]), np.diag([1.0, 1e-6]))):
            assert _equilibrated_rank(L @ M @ R) == rank, (ratio, L[0, 0])
    assert _equilibrated_rank(np.zeros((2, 3))) == 0
    assert _equilibrated_rank(np.zeros((0, 2))) == 0
    assert _equilibrated_rank([[1e-300, 0.0], [0.0, 0.0]]) == 1    # tiny, but not zero


def test_a_b_of_no_rows_is_not_turned_into_a_column():
    """Only a single row is taken as a column: a 0 x 3 B for three states is refused as given,
    not read as the 3 x 0 B of a system without inputs (which is accepted)."""
    with pytest.raises(ValueError, match=r"^B must have 3 rows, got shape \(0, 3\)$"):
        StateSpace(A3, np.zeros((0, 3)))
    _refused("B", r"must have 3 rows \(one per state of A\), got shape \(0, 3\)",
             lambda: ctrb(A3, np.zeros((0, 3))))
    s = StateSpace(A3, np.zeros((3, 0)))
    assert (s.nu, s.B.shape, s.D.shape) == (0, (3, 0), (3, 0))


def test_pbh_counts_an_eigenvalue_exactly_at_the_tolerance_as_marginal():
    """Re λ >= −1e-9 max(1, |λ|) includes its bound: λ = −1e-9 (a 1 x 1 A, its eigenvalue exactly
    the entry) with no input reaching it is not stabilisable (nor detectable without output);
    λ = −2e-9 is stable, so both hold."""
    assert np.linalg.eigvals(np.array([[-1e-9]]))[0] == -1e-9
    assert not is_stabilisable([[-1e-9]], [[0.0]])
    assert not is_detectable([[-1e-9]], [[0.0]])
    assert is_stabilisable([[-2e-9]], [[0.0]]) and is_detectable([[-2e-9]], [[0.0]])
