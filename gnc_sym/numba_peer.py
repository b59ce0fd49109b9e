"""The same step as numba code: the benchmark's peer (``gnc-sym bench``, optional ``bench`` extra).

A user who does not generate C would write the loop with numba's ``@njit``. To compare like with
like, :func:`numba_step` writes the very SX graph of a CasADi step as Python source, one line per
SX instruction in CasADi's order (``Function.instruction_id``, ``instruction_input``,
``instruction_output``, ``instruction_constant``), and compiles it with ``numba.njit``: the same
operations, in the same order, as the generated C. :func:`numba_monte_carlo` runs M independent
runs of N steps with ``numba.prange`` (numba's OpenMP-like threading layer) over the runs.

References
----------
numba documentation, "Automatic parallelization with @jit" (``prange``) and "Supported Python
features" (``math``); CasADi API, ``Function.instruction_*``.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["available", "numba_source", "numba_step", "numba_monte_carlo"]

_BINARY = {"OP_ADD": "{a} + {b}", "OP_SUB": "{a} - {b}", "OP_MUL": "{a} * {b}",
           "OP_DIV": "{a} / {b}", "OP_ATAN2": "math.atan2({a}, {b})",
           "OP_LT": "1.0 if {a} < {b} else 0.0", "OP_LE": "1.0 if {a} <= {b} else 0.0",
           "OP_EQ": "1.0 if {a} == {b} else 0.0", "OP_NE": "1.0 if {a} != {b} else 0.0",
           "OP_IF_ELSE_ZERO": "{b} if {a} != 0.0 else 0.0",
           # C's fmin/fmax: a NaN argument gives the other one (Python's and numba's min/max
           # return a first-argument NaN)
           "OP_FMIN": "({b} if {a} != {a} else min({a}, {b}))",
           "OP_FMAX": "({b} if {a} != {a} else max({a}, {b}))",
           "OP_POW": "{a} ** {b}", "OP_CONSTPOW": "{a} ** {b}",
           "OP_AND": "1.0 if ({a} != 0.0 and {b} != 0.0) else 0.0",
           "OP_OR": "1.0 if ({a} != 0.0 or {b} != 0.0) else 0.0"}
_UNARY = {"OP_NEG": "-{a}", "OP_SQ": "{a} * {a}", "OP_TWICE": "2.0 * {a}",
          "OP_NOT": "1.0 if {a} == 0.0 else 0.0", "OP_ASSIGN": "{a}", "OP_INV": "1.0 / {a}",
          "OP_SIGN": "(-1.0 if {a} < 0.0 else (1.0 if {a} > 0.0 else {a}))",
          "OP_FABS": "abs({a})"}
for _f in ("sin", "cos", "tan", "asin", "acos", "atan", "exp", "log", "sqrt", "sinh", "cosh",
           "tanh"):
    _UNARY[f"OP_{_f.upper()}"] = f"math.{_f}({{a}})"
# C's floor and ceil, not Python's: math.floor/ceil return an int, which loses the sign of a zero
# result (C: ceil(-0.5) = -0.0) and fails for inf and NaN; a float of 2^52 or more (or inf, NaN)
# is its own floor and ceiling, and a zero result has the sign of the argument
for _f in ("floor", "ceil"):
    _UNARY[f"OP_{_f.upper()}"] = (f"(math.copysign(float(math.{_f}({{a}})), {{a}}) "
                                  f"if abs({{a}}) < 4503599627370496.0 else {{a}})")


def available() -> bool:
    """Whether numba is installed (``pip install "gnc_sym[bench]"``)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def numba_source(f: ca.Function, name: str = "step") -> str:
    """Python source of ``def name(in0, in1, ..., out0)``: the SX graph of ``f``, one line per
    instruction, writing the first output's nonzeros into ``out0`` (the other outputs dropped).

    Raises ``ValueError`` for an MX Function or an operation without a translation.
    """
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()} is not an SX Function")
    ops = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    args = [f"in{i}" for i in range(f.n_in())] + ["out0"]
    lines = [f"def {name}({', '.join(args)}):"]
    for k in range(f.n_instructions()):
        op = ops.get(f.instruction_id(k))
        i_in, i_out = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_INPUT":
            lines.append(f"    w{i_out[0]} = in{i_in[0]}[{i_in[1]}]")
        elif op == "OP_OUTPUT":
            if i_out[0] == 0:
                lines.append(f"    out0[{i_out[1]}] = w{i_in[0]}")
        elif op == "OP_CONST":
            lines.append(f"    w{i_out[0]} = {float(f.instruction_constant(k))!r}")
        elif op in _BINARY:
            lines.append(f"    w{i_out[0]} = " + _BINARY[op].format(a=f"w{i_in[0]}",
                                                                     b=f"w{i_in[1]}"))
        elif op in _UNARY:
            lines.append(f"    w{i_out[0]} = " + _UNARY[op].format(a=f"w{i_in[0]}"))
        else:
            raise ValueError(f"{f.name()}: no numba translation of {op}")
    lines.append("    return 0")
    return "\n".join(lines).replace("inf", "math.inf") + "\n"


def numba_step(f: ca.Function):
    """``f``'s first output as a numba ``@njit`` function ``step(x, p, ..., out)``; ``None``
    without numba. Compiled on its first call."""
    if not available():
        return None
    import numba

    env = {"math": math}
    exec(compile(numba_source(f), f"<numba {f.name()}>", "exec"), env)   # noqa: S102
    return numba.njit(fastmath=False, cache=False)(env["step"])


def numba_monte_carlo(f: ca.Function):
    """``mc(X0 (M, nx), P (M, np), N, XF (M, nx))``: M runs of N steps of ``f(x, p)`` in a numba
    ``prange`` loop (threads: ``numba.set_num_threads``), each run with its own two state
    buffers; ``None`` without numba."""
    step = numba_step(f)
    if step is None:
        return None
    import numba

    @numba.njit(parallel=True, fastmath=False, cache=False)
    def mc(X0, P, N, XF):   # pragma: no cover - compiled by numba
        M, nx = X0.shape
        for j in numba.prange(M):
            x = X0[j].copy()
            xn = np.empty(nx)
            for _k in range(N):
                step(x, P[j], xn)
                x, xn = xn, x
            XF[j] = x
        return 0

    return mc
