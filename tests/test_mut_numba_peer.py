"""gnc_sym.numba_peer against CasADi's own VM evaluation (issue 24, mutation score).

The generated source is run as plain Python (no numba needed) and compared bit for bit with
``Function.__call__`` (CasADi's virtual machine), the independent evaluation of the same graph;
the one numba test (skipped without the ``bench`` extra) compiles one tiny step and one Monte
Carlo of three runs, compared with the VM iterated in Python.
"""
import math
import sys

import casadi as ca
import numpy as np
import pytest

from gnc_sym import numba_peer


def _python(f, name="step"):
    env = {"math": math}
    exec(numba_peer.numba_source(f, name), env)   # noqa: S102 - our own generated source
    return env[name]


def _vm(f, *args):
    return np.array(f(*args)[0] if f.n_out() > 1 else f(*args)).ravel()


def test_two_inputs_two_outputs_only_the_first_written_in_its_order():
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y0 = ca.vertcat(x[2] - p[1], x[0] / p[0], p[1] - x[1], ca.sin(x[1]) * p[0])
    f = ca.Function("two", [x, p], [y0, ca.vertcat(x[0] * 7, x[1])])
    src = numba_peer.numba_source(f, "kern")
    assert src.startswith("def kern(in0, in1, out0):\n") and src.endswith("    return 0\n")
    step = _python(f, "kern")
    xv, pv = np.array([0.3, -1.7, 2.5]), np.array([1.9, -0.4])
    out = np.full(4, np.nan)
    assert step(xv, pv, out) == 0
    assert out.tobytes() == _vm(f, xv, pv).tobytes()
    assert out.tolist() == [2.5 + 0.4, 0.3 / 1.9, -0.4 + 1.7, math.sin(-1.7) * 1.9]


def test_a_sparse_first_output_writes_its_nonzeros_only():
    x = ca.SX.sym("x", 2)
    y = ca.SX(3, 1)
    y[2] = x[0] - x[1]                       # one structural nonzero, at row 2
    f = ca.Function("sp", [x], [y])
    out = np.full(1, np.nan)
    _python(f)(np.array([5.0, 1.5]), out)
    assert out.tolist() == [3.5]


@pytest.mark.filterwarnings("ignore:.*encountered in scalar:RuntimeWarning")   # 0/0, 0**-x
@pytest.mark.parametrize("op", [
    lambda a, b: a - b, lambda a, b: a / b, lambda a, b: ca.atan2(a, b), lambda a, b: a ** b,
    lambda a, b: a ** 3, lambda a, b: a < b, lambda a, b: a <= b, lambda a, b: a == b,
    lambda a, b: a != b, lambda a, b: ca.fmin(a, b), lambda a, b: ca.fmax(a, b),
    lambda a, b: ca.if_else(a, b, 0), lambda a, b: ca.logic_and(a, b),
    lambda a, b: ca.logic_or(a, b), lambda a, b: -a, lambda a, b: a * a, lambda a, b: 2 * a,
    lambda a, b: 1 / a, lambda a, b: ca.sign(a), lambda a, b: ca.fabs(a),
    lambda a, b: ca.logic_not(a), lambda a, b: ca.sin(a), lambda a, b: ca.cos(a),
    lambda a, b: ca.tan(a), lambda a, b: ca.asin(a / 4), lambda a, b: ca.acos(a / 4),
    lambda a, b: ca.atan(a), lambda a, b: ca.exp(a), lambda a, b: ca.log(b),
    lambda a, b: ca.sqrt(b), lambda a, b: ca.floor(a), lambda a, b: ca.ceil(a),
    lambda a, b: ca.sinh(a), lambda a, b: ca.cosh(a), lambda a, b: ca.tanh(a)])
def test_each_operation_is_casadis_bit_for_bit(op):
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = ca.Function("op", [a, b], [op(a, b)])
    step = _python(f)
    for av, bv in [(1.5, 2.0), (-0.75, 0.5), (0.0, 3.0), (2.0, 2.0), (-3.0, 1.25), (0.0, 0.0)
                   if "log" not in f.str(True) else (1.0, 1.0)]:
        got = np.empty(1)
        step(np.array([av]), np.array([bv]), got)
        want = _vm(f, av, bv)
        assert got.tobytes() == want.tobytes() or (np.isnan(got[0]) and np.isnan(want[0]))


@pytest.mark.parametrize("fn", [ca.floor, ca.ceil])
def test_floor_and_ceil_are_cs_keeping_the_sign_of_zero_and_inf(fn):
    a = ca.SX.sym("a")
    f = ca.Function("fc", [a], [fn(a)])
    step = _python(f)
    for v in (-0.75, -0.0, 0.0, 0.25, -2.5, 3.0, 2.0 ** 60 + 2.0 ** 10, -math.inf, math.inf,
              math.nan, 4503599627370495.5):
        got = np.empty(1)
        step(np.array([v]), got)
        want = _vm(f, v)
        assert got.tobytes() == want.tobytes() or (np.isnan(got[0]) and np.isnan(want[0])), v


def test_fmin_and_fmax_of_a_nan_are_the_other_argument_as_in_c():
    """C99 F.9.9.2-3: fmin(NaN, y) = fmin(y, NaN) = y (CasADi's VM and its C); Python's and
    numba's min/max return a NaN given first. Run as Python and, with numba, compiled."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = ca.Function("mm", [a, b], [ca.vertcat(ca.fmin(a, b), ca.fmax(a, b))])
    nan = math.nan
    want = {(nan, 1.5): [1.5, 1.5], (-2.0, nan): [-2.0, -2.0], (nan, -0.0): [-0.0, -0.0],
            (0.5, -3.0): [-3.0, 0.5]}
    steps = [_python(f)]
    if numba_peer.available():
        steps.append(numba_peer.numba_step(f))
    for step in steps:
        for (av, bv), w in want.items():
            out = np.full(2, 7.0)
            step(np.array([av]), np.array([bv]), out)
            assert out.tobytes() == np.array(w).tobytes() == _vm(f, av, bv).tobytes(), (av, bv)
        out = np.empty(2)
        step(np.array([nan]), np.array([nan]), out)
        assert np.isnan(out).all()


def test_infinite_constants_are_written_as_math_inf():
    x = ca.SX.sym("x")
    f = ca.Function("inf", [x], [ca.vertcat(ca.if_else(x > 0, ca.inf, -ca.inf), x * ca.inf)])
    src = numba_peer.numba_source(f)
    assert "math.inf" in src and "= inf" not in src
    out = np.empty(2)
    _python(f)(np.array([2.0]), out)
    assert out.tolist() == [math.inf, math.inf]
    _python(f)(np.array([-2.0]), out)
    assert out.tolist() == [-math.inf, -math.inf]


def test_refusals_name_the_function_and_the_operation():
    x = ca.MX.sym("x")
    with pytest.raises(ValueError, match="^mxf is not an SX Function$"):
        numba_peer.numba_source(ca.Function("mxf", [x], [2 * x]))
    s = ca.SX.sym("s")
    with pytest.raises(ValueError, match="erff: no numba translation of OP_ERF"):
        numba_peer.numba_source(ca.Function("erff", [s], [ca.erf(s)]))


def test_without_numba_there_is_no_step_and_no_monte_carlo(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)      # import numba -> ImportError
    assert numba_peer.available() is False
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [x + 1])
    assert numba_peer.numba_step(f) is None and numba_peer.numba_monte_carlo(f) is None


def test_compiled_step_and_monte_carlo_are_the_vm_bit_for_bit(monkeypatch, tmp_path):
    numba = pytest.importorskip("numba")
    assert numba_peer.available() is True
    # compiled fresh, never cached: numba's cache=True writes index and object files beside the
    # installed package (here redirected to tmp_path, which must stay empty)
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    # x0 p0 + x1 with x0 = p0 = 1 + 2^-30, x1 = -(1 + 2^-29): the product rounds to 1 + 2^-29, so
    # 0.0 exactly; fastmath would contract it to a fused multiply-add, 2^-60
    xn = ca.vertcat(x[0] * p[0] + x[1], 0.5 * x[1] - x[0] * 0.125)
    f = ca.Function("stp", [x, p], [xn])
    step = numba_peer.numba_step(f)
    a = 1 + 2.0 ** -30
    out = np.empty(2)
    step(np.array([a, -(1 + 2.0 ** -29)]), np.array([a]), out)
    assert out.tolist() == [0.0, -0.5 * (1 + 2.0 ** -29) - a * 0.125]
    mc = numba_peer.numba_monte_carlo(f)
    assert mc.targetoptions.get("parallel") is True
    X0 = np.array([[1.5, 0.25], [-2.0, 1.0], [0.0, -3.0]])
    P = np.array([[0.5], [-1.0], [2.0]])
    XF = np.full((3, 2), np.nan)
    assert mc(X0, P, 4, XF) == 0
    for j in range(3):
        xj = X0[j]
        for _ in range(4):
            xj = _vm(f, xj, P[j])
        assert XF[j].tobytes() == xj.tobytes(), j
    mc(X0, P, 0, XF)                                          # no step: the start
    assert XF.tobytes() == X0.tobytes()
    assert list(tmp_path.rglob("*")) == []
