"""The benchmark's numba peer is the same step: its source, run as plain Python (no numba
needed), gives the CasADi VM's numbers bit for bit, on the ship loop and on an op-rich toy."""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import numba_peer


def _python_step(f):
    env = {"math": math}
    exec(numba_peer.numba_source(f), env)   # noqa: S102 - our own generated source
    return env["step"]


def test_source_of_the_ship_loop_step_is_the_vm_step_bit_for_bit():
    from gnc_sym.derivations import ship_scenarios as sc

    P = sc._resolve(None)
    wpm = sc._waypoint_manager(P)
    st = sc.closed_loop_step(wpm, P["h"])
    from gnc_sym import simulate as sm

    step = _python_step(st.function)
    x0 = dict(zip(sc.STATE_NAMES, sc._x0(wpm)))
    vm = sm.simulate(st, x0, 6000, params=sc._loop_params(P), backend="vm")
    assert vm.x[-1, 4] > vm.x[0, 4]   # past a waypoint switch (floor, comparisons, if_else)
    p = st.param_vector(sc._loop_params(P))
    x, got = vm.x[0].copy(), np.empty(5)
    for k in range(6000):
        step(x, np.zeros(0), p, got)
        assert got.tobytes() == vm.x[k + 1].tobytes(), k
        x = got.copy()


def test_every_translated_operation_matches_casadi():
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.atan2(x[0], x[1]), ca.sign(x[2]) * ca.fabs(x[0]), ca.fmin(x[0], x[1]),
                   ca.fmax(x[0], x[1]), ca.if_else(x[0] < x[1], ca.exp(x[2]), ca.sqrt(x[1] ** 2)),
                   ca.logic_and(x[0] > 0, x[1] <= 1), ca.logic_or(x[0] == 0, ca.logic_not(x[2])),
                   ca.tanh(x[0]) + ca.floor(x[1]) + ca.ceil(x[2]) + 1 / x[1] + x[0] ** 3)
    f = ca.Function("ops", [x], [y])
    step = _python_step(f)
    rng = np.random.default_rng(3)
    for v in list(rng.normal(size=(50, 3)) * 3) + [np.array([0.0, 2.0, -0.0])]:
        got = np.empty(8)
        step(v, got)
        assert got.tobytes() == np.array(f(v)).ravel().tobytes()


def test_an_untranslatable_function_is_refused():
    x = ca.MX.sym("x")
    with pytest.raises(ValueError, match="not an SX Function"):
        numba_peer.numba_source(ca.Function("mx", [x], [2 * x]))
