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
