"""Mutation-score tests of gnc_sym/control.py (issue 24): saturate, pd_heading, pi_antiwindup.

Every expected value is worked by hand in the comment beside it (the law's definition,
[BM12] §6.5 and [F21] §15.3), never recomputed with the code under test. The numeric and the
CasADi branch of each law are checked against the same hand values.
"""
import math
import re

import casadi as ca
import numpy as np
import pytest

from gnc_sym.control import pd_heading, pi_antiwindup, saturate


def _ca_eval(fn, *vals):
    """Evaluate ``fn`` on CasADi SX symbols at ``vals`` (every output as a float)."""
    syms = [ca.SX.sym(f"a{i}") for i in range(len(vals))]
    out = fn(*syms)
    out = out if isinstance(out, tuple) else (out,)
    f = ca.Function("f", syms, [ca.SX(o) for o in out])
    res = f(*vals)
    res = res if isinstance(res, tuple) else (res,)
    return tuple(float(r) for r in res)


# (u, lo, hi, sat(u)) by hand
SAT = [(2.0, -1.0, 1.5, 1.5), (1.5, -1.0, 1.5, 1.5), (-3.0, -1.0, 1.5, -1.0),
       (-1.0, -1.0, 1.5, -1.0), (0.25, -1.0, 1.5, 0.25), (0.7, 0.2, 0.9, 0.7),
       (0.1, 0.2, 0.9, 0.2), (5.0, 0.2, 0.9, 0.9)]


@pytest.mark.parametrize("u, lo, hi, want", SAT)
def test_saturate_numbers_and_casadi_by_hand(u, lo, hi, want):
    assert saturate(u, lo, hi) == want
    assert _ca_eval(lambda a: saturate(a, lo, hi), u) == (want,)
    assert _ca_eval(lambda a, b, c: saturate(a, b, c), u, lo, hi) == (want,)


def test_saturate_symmetric_limit_and_types():
    # saturate(u, 0.5) is sat on [-0.5, 0.5]
    assert saturate(0.7, 0.5) == 0.5 and saturate(-0.7, 0.5) == -0.5
    assert saturate(0.3, 0.5) == 0.3 and saturate(-0.3, 0.5) == -0.3
    assert _ca_eval(lambda a: saturate(a, 0.5), -0.7) == (-0.5,)
    assert _ca_eval(lambda a: saturate(a, 0.5), 0.7) == (0.5,)
    assert type(saturate(0.2, 1.0)) is float
    arr = saturate(np.array([-2.0, 0.1, 3.0]), 1.0)
    assert isinstance(arr, np.ndarray) and arr.tolist() == [-1.0, 0.1, 1.0]
    # a symbolic limit with a numeric u takes the CasADi branch
    lim = ca.SX.sym("m")
    f = ca.Function("f", [lim], [saturate(2.0, lim)])
    assert float(f(1.25)) == 1.25


def test_saturate_equal_limits_pass_and_inverted_limits_refused():
    assert saturate(3.0, 0.4, 0.4) == 0.4          # lo == hi is allowed: the single value
    with pytest.raises(ValueError, match="lower limit"):
        saturate(0.0, 1.0, 0.5)


def test_saturate_nan_stays_nan_in_casadi():
    (v,) = _ca_eval(lambda a: saturate(a, -1.0, 1.0), float("nan"))
    assert math.isnan(v)


@pytest.mark.parametrize("psi, psi_d, r, Kp, Kd, dmax, want", [
    # -Kp*ssa(psi - psi_d) - Kd*r by hand
    (0.3, 0.1, 0.05, 2.0, 4.0, None, -2.0 * 0.2 - 4.0 * 0.05),            # -0.6
    (0.1, 0.3, -0.05, 2.0, 4.0, None, 2.0 * 0.2 + 4.0 * 0.05),            # +0.6
    (0.3, 0.1, 0.05, 2.0, 4.0, 0.5, -0.5),                                # clipped at -0.5
    (0.1, 0.3, -0.05, 2.0, 4.0, 0.5, 0.5),                                # clipped at +0.5
    (0.3, 0.1, 0.0, 1.0, 0.0, 0.5, -0.2),                                 # within the limit
    # across the cut: psi - psi_d = -6.26 rad, ssa = -6.26 + 2 pi = 0.023185...
    (-3.13, 3.13, 0.0, 1.0, 0.0, None, -(-6.26 + 2 * math.pi)),
])
def test_pd_heading_by_hand(psi, psi_d, r, Kp, Kd, dmax, want):
    assert pd_heading(psi, psi_d, r, Kp, Kd, dmax) == pytest.approx(want, abs=1e-12)
    got = _ca_eval(lambda a, b, c: pd_heading(a, b, c, Kp, Kd, dmax), psi, psi_d, r)
    assert got[0] == pytest.approx(want, abs=1e-12)


# (e, z, kp, ki, lo, hi, ff, d, u, zdot) by hand: v = ff + kp e + ki z - d
PI = [
    (1.0, 0.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, 1.0, 0.0),    # v = 2 > hi, ki e > 0: frozen
    (-1.0, 3.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, 1.0, -1.0),  # v = -2 + 3 = 1 = hi: integrates
    (-1.0, 4.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, 1.0, -1.0),  # v = 2 > hi, ki e < 0: unwinds
    (-1.0, 0.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, -1.0, 0.0),  # v = -2 < lo, ki e < 0: frozen
    (1.0, -4.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, -1.0, 1.0),  # v = -2 < lo, ki e > 0: unwinds
    (0.2, 0.1, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, 0.5, 0.2),    # v = 0.5 inside: integrates
    # negative ki: v = 0.5*1 + (-1)*(-3) = 3.5 > hi, ki e = -1 < 0: integrates
    (1.0, -3.0, 0.5, -1.0, -1.0, 1.0, 0.0, 0.0, 1.0, 1.0),
    # negative ki, e = -1: v = -0.5 - 3 = -3.5 < lo, ki e = 1 > 0: integrates
    (-1.0, 3.0, 0.5, -1.0, -1.0, 1.0, 0.0, 0.0, -1.0, -1.0),
    # negative ki, e = -1: v = -0.5 + 3 = 2.5 > hi, ki e = 1 > 0: frozen
    (-1.0, -3.0, 0.5, -1.0, -1.0, 1.0, 0.0, 0.0, 1.0, 0.0),
    # ff and d: v = 0.3 + 1*0.1 + 0 - 0.25 = 0.15 on [0, 1]
    (0.1, 0.0, 1.0, 2.0, 0.0, 1.0, 0.3, 0.25, 0.15, 0.1),
    # d pulls v below lo: v = 0.3 + 0.1 - 0.6 = -0.2 < lo = 0 with ki e > 0: integrates
    (0.1, 0.0, 1.0, 2.0, 0.0, 1.0, 0.3, 0.6, 0.0, 0.1),
    # ff pushes v above hi: v = 1.2 + 0.1 = 1.3 > 1, ki e > 0: frozen
    (0.1, 0.0, 1.0, 2.0, 0.0, 1.0, 1.2, 0.0, 1.0, 0.0),
    # exactly at the limit (v = hi = 1, not above): integrates
    (0.5, 0.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, 1.0, 0.5),
    # exactly at the lower limit (v = lo = -1): integrates
    (-0.5, 0.0, 2.0, 1.0, -1.0, 1.0, 0.0, 0.0, -1.0, -0.5),
    # ki = 0 (P only) above the limit: ki e = 0 is not > 0, z integrates
    (1.0, 0.0, 2.0, 0.0, -1.0, 1.0, 0.0, 0.0, 1.0, 1.0),
]


@pytest.mark.parametrize("e, z, kp, ki, lo, hi, ff, d, u, zdot", PI)
def test_pi_antiwindup_every_branch_by_hand(e, z, kp, ki, lo, hi, ff, d, u, zdot):
    got = pi_antiwindup(e, z, kp, ki, lo, hi, ff=ff, d=d)
    assert got[0] == pytest.approx(u, abs=1e-12) and got[1] == pytest.approx(zdot, abs=1e-12)
    assert type(got[1]) is float
    sym = _ca_eval(lambda a, b: pi_antiwindup(a, b, kp, ki, lo, hi, ff=ff, d=d), e, z)
    assert sym == pytest.approx((u, zdot), abs=1e-12)
    # every argument symbolic (a compiled loop tunes gains, limits, trim and damping at run time)
    allsym = _ca_eval(lambda *a: pi_antiwindup(a[0], a[1], a[2], a[3], a[4], a[5], ff=a[6],
                                               d=a[7]), e, z, kp, ki, lo, hi, ff, d)
    assert allsym == pytest.approx((u, zdot), abs=1e-12)


def test_state_feedback_refuses_a_gain_that_is_not_numbers():
    from gnc_sym.control import state_feedback
    from gnc_sym.errors import ModelError
    from gnc_sym.linear import StateSpace

    sys = StateSpace(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
                     state_names=["psi", "r"], input_names=["delta"])
    with pytest.raises(ModelError, match="K must be a 1x2 array of numbers"):
        state_feedback(sys, [[1j, 1.0]])                # float(1j): a TypeError
    with pytest.raises(ModelError, match="K must be a 1x2 array of numbers"):
        state_feedback(sys, [["fast", 1.0]])            # float("fast"): a ValueError


def test_state_feedback_renamed_measurements():
    from gnc_sym.control import state_feedback
    from gnc_sym.errors import ModelError
    from gnc_sym.linear import StateSpace

    # x_a = [z; psi; r], z' = psi
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    sys = StateSpace(A, np.array([[0.0], [0.0], [1.0]]), state_names=["z", "psi", "r"],
                     input_names=["delta"])
    K = [[0.5, 2.0, 3.0]]
    c = state_feedback(sys, K, integral=["z"], inputs={"psi": "psi_hat", "r": "r_hat"})
    assert c.input_names == ["psi_hat", "r_hat"] and c.state_names == ["z"]
    with pytest.raises(ModelError, match="inputs= key 'z' is not a measured state"):
        state_feedback(sys, K, integral=["z"], inputs={"z": "z_hat"})
    with pytest.raises(ModelError, match="inputs= key 'q' is not a measured state"):
        state_feedback(sys, K, integral=["z"], inputs={"q": "q_hat"})


@pytest.mark.parametrize("K, shape", [([[1.0, 2.0, 3.0]], "(1, 3)"),          # one column too many
                                      ([[1.0, 2.0], [3.0, 4.0]], "(2, 2)"),   # one row too many
                                      ([[1.0], [2.0]], "(2, 1)")])            # transposed
def test_state_feedback_refuses_a_gain_of_any_other_shape(K, shape):
    # a 1-input, 2-state design takes exactly a 1x2 K: a larger one is refused too, not cut down
    # to its first entries
    from gnc_sym.control import state_feedback
    from gnc_sym.errors import ModelError
    from gnc_sym.linear import StateSpace

    sys = StateSpace(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
                     state_names=["psi", "r"], input_names=["delta"])
    msg = r"K must be 1x2 \(inputs .*, got shape " + re.escape(shape)
    with pytest.raises(ModelError, match=msg):
        state_feedback(sys, K)


def test_saturate_derivative_at_the_closed_limits_is_the_linear_branch():
    # sat(u) on [lo, hi] with u = lo or u = hi exactly: the value is the limit either way, and
    # both ends alike keep the linear branch's slope d sat/du = 1 (a linearisation at a trim on
    # the limit, e.g. a throttle trimmed at 0, keeps the actuator's effect); strictly outside
    # the slope is 0
    a = ca.SX.sym("a")
    jac = ca.Function("j", [a], [ca.jacobian(saturate(a, -1.0, 1.5), a)])
    assert [float(jac(u)) for u in (-1.0, 1.5, 0.2, -1.2, 1.7)] == [1.0, 1.0, 1.0, 0.0, 0.0]


def test_state_feedback_acts_on_the_error_from_the_setpoint_by_hand():
    # u = -K (x - x_ref): K = [2, 3] on (psi, r), psi_ref = 0.3, at psi = 0.1, r = 0.05:
    # delta = -(2 (0.1 - 0.3) + 3 * 0.05) = -(-0.4 + 0.15) = 0.25
    from gnc_sym.control import state_feedback
    from gnc_sym.linear import StateSpace

    sys = StateSpace(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
                     state_names=["psi", "r"], input_names=["delta"])
    c = state_feedback(sys, [[2.0, 3.0]], setpoints={"psi": "psi_ref"})
    p = dict(zip(c.param_names, c.param_values()))
    assert p["psi_ref"] == 0.0
    p["psi_ref"] = 0.3
    y = ca.Function("y", [c.x, c.u, c.p], [c.y])
    u = {"psi": 0.1, "r": 0.05}
    got = float(y(ca.DM(0, 1), [u[n] for n in c.input_names], [p[n] for n in c.param_names]))
    assert got == pytest.approx(0.25, abs=1e-15)
