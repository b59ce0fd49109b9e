"""The compile-once C driver of gnc_sym.simulate: its fast builds give the plain build's bits.

The driver inlines the step into its loops (``flatten``), tells the compiler which pointers are
non-null, drops the outputs nobody stores in the Monte Carlo loop (a large step: inlines it into
one wrapper the loops call) and, with GCC on x86-64 Linux, is compiled twice (``target_clones``:
AVX, where ``floor`` is one ``vroundsd``, and any x86-64). None of that may change a number:
each build is compared bit for bit with an ordinary call of the step (``-DGNC_PLAIN_DRIVER``)
and with the CasADi VM.
"""
import casadi as ca
import numpy as np
import pytest

from gnc_sym import codegen, simulate as sm
from gnc_sym.errors import SimulationError

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def _ship():
    from gnc_sym.derivations import ship_scenarios as sc

    P = sc._resolve(None)
    wpm = sc._waypoint_manager(P)
    step = sc.closed_loop_step(wpm, P["h"])
    return step, sc._x0(wpm), step.param_vector(sc._loop_params(P))


def _build(f, define):
    """``f`` with the driver compiled with DEFAULT_FLAGS plus ``-D<define>`` (None: as shipped)."""
    prefix = f"gnc_{f.name()}"
    flags = list(codegen.DEFAULT_FLAGS) + ([f"-D{define}"] if define else [])
    lib = codegen.build_library([f], name=prefix, flags=flags,
                                extra_source=sm._driver_source(f, prefix),
                                symbols=[f"{prefix}_traj", f"{prefix}_mc"])
    return sm.CompiledRun(f, lib, prefix, openmp=False)


@needs_cc
@pytest.mark.parametrize("limit", [sm.INLINE_LIMIT, 0], ids=["inlined", "wrapper"])
def test_every_driver_build_gives_the_same_bits_as_a_plain_call_and_the_vm(limit, monkeypatch):
    """Ship-waypoints mission (ssa's floor twice per step, atan, four sin/cos pairs, waypoint
    switches by comparison): the trajectory, the rudder, the Monte Carlo final state (outputs not
    stored: their work is dead code there) and the stored rows agree bit for bit between the
    shipped driver, the one without target clones, the plain call, the one with glibc's errno
    wrappers (codegen.direct_libm off) and the CasADi VM, with the
    step inlined into the loops and (INLINE_LIMIT = 0, as for a large step) into a wrapper."""
    monkeypatch.setattr(sm, "INLINE_LIMIT", limit)
    step, x0, p = _ship()
    f = sm._dense_step(step.function)
    N = 10000
    vm = sm.simulate(step.function, x0, N, params=p, backend="vm")
    assert len(np.unique(vm.x[:, 4])) >= 3   # two waypoint switches: the select branches run
    wrapper = f"static GNC_FLATTEN GNC_CLONES int gnc_{f.name()}__step("
    assert (wrapper in sm._driver_source(f, f"gnc_{f.name()}")) == (limit == 0)
    runs = {d: _build(f, d) for d in (None, "GNC_NO_TARGET_CLONES", "GNC_PLAIN_DRIVER",
                                      "GNC_LIBM_WRAPPERS")}
    for define, run in runs.items():
        X, outs, bad = run.trajectory(N, x0, [(None, 0), (p, 0)])
        assert bad is None
        assert X.tobytes() == vm.x.tobytes(), define
        assert outs[0][:, 0].tobytes() == vm.outputs["y"].tobytes(), define
        XF, _, _ = run.mc(2, N, np.array([x0, x0]), [(None, 0, 0), (p[None, :], 0, 0)])
        assert XF.tobytes() == np.array([vm.x[-1], vm.x[-1]]).tobytes(), define
        XF2, TR, TO = run.mc(1, N, x0[None, :], [(None, 0, 0), (p[None, :], 0, 0)],
                             rows=[2, 4], out_rows=[0])
        assert XF2[0].tobytes() == vm.x[-1].tobytes(), define
        assert TR[0].tobytes() == vm.x[:, [2, 4]].tobytes(), define
        assert TO[0, :, 0].tobytes() == vm.outputs["y"].tobytes(), define


@needs_cc
@pytest.mark.parametrize("backend, terms", [("vm", 64), ("c", 64), ("c", 0)],
                         ids=["vm", "c-sum", "c-loops"])
def test_finite_values_whose_sum_overflows_are_not_reported(backend, terms, monkeypatch):
    """x_{k+1} = x_k with x = (1e308, 1e308) and y = x_0: every value is finite but their sum is
    +inf. The C driver's quick test (the sum of a step's values, times 0) flags the step; the
    values looked at one by one are all finite, so the run goes on to the end; an Inf from
    step 3 on (x_0 doubled when k = 3 via the counter state) is still reported at its step.
    SCAN_TERMS = 0: the sum made in loops, as for a step with many outputs."""
    monkeypatch.setattr(sm, "SCAN_TERMS", terms)
    x = ca.SX.sym("x", 3)
    keep = ca.Function("keep", [x], [x, x[0]], ["x"], ["x_next", "y"])
    r = sm.simulate(keep, [1e308, 1e308, 0.0], 20, backend=backend)
    assert np.all(r.x == np.array([1e308, 1e308, 0.0])) and np.all(r.outputs["y"] == 1e308)
    # x_2 doubles when the counter x_2 reaches 3: x_0 = 2e308 = inf in row 4 (after step 3)
    grow = ca.Function("grow", [x], [ca.vertcat(ca.if_else(x[2] == 3, 2 * x[0], x[0]), x[1],
                                                x[2] + 1), x[1]], ["x"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"Inf at step 4 \(t = 4 \(steps\)\) in state\(s\) x\[0\]"):
        sm.simulate(grow, [1e308, 1e308, 0.0], 20, backend=backend)


def _libm_cases():
    """(x, y) pairs at the edges of exp, log, pow and atan2: overflow, underflow, subnormal
    results, zeros of both signs, infinities, NaN, out-of-domain arguments, and ordinary
    values drawn at random."""
    inf, nan = np.inf, np.nan
    edge = [(710.0, 2.0), (-746.0, 0.5), (-708.5, 1e-310), (0.0, -0.0), (-0.0, 0.0),
            (-0.0, -0.0), (inf, -inf), (-inf, inf), (nan, 1.0), (1.0, nan), (-8.0, 1 / 3),
            (0.0, -1.0), (-1.0, inf), (1e-300, 1e300), (-1e-300, -1e300), (-2.0, -3.0),
            (1.0, 0.0), (5e-324, 1e308)]
    rng = np.random.default_rng(5)
    rand = np.column_stack([rng.uniform(-30, 30, 200), rng.uniform(1e-3, 40, 200)])
    return np.vstack([np.array(edge), rand])


@needs_cc
def test_direct_libm_gives_the_wrapped_calls_bits():
    """exp, log, pow and atan2 past glibc's errno wrappers (codegen.direct_libm, the default on
    x86-64 glibc): at every edge case and at random arguments the values are bitwise those of
    the ordinary calls (-DGNC_LIBM_WRAPPERS), and those of the CasADi VM (C++ std functions)
    up to the sign of a NaN (the VM's log of a negative number is a NaN of the other sign)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("libm_edges", [x, y],
                    [ca.vertcat(ca.exp(x), ca.log(y), ca.log(x), ca.power(x, y),
                                ca.power(y, x), ca.atan2(x, y), ca.atan2(y, x))])
    xy = _libm_cases()
    F = f.map(len(xy))
    vm = np.array(F(xy[:, 0], xy[:, 1]))
    src = codegen.direct_libm("#include <math.h>\n")
    assert all(f"__{n}_finite@GLIBC_2.15" in src for n in ("exp", "log", "pow", "atan2"))
    got = {}
    for define in (None, "GNC_LIBM_WRAPPERS"):
        flags = list(codegen.DEFAULT_FLAGS) + ([f"-D{define}"] if define else [])
        c = codegen.compile_functions([F], name=f"gnc_libm_{define or 'direct'}", flags=flags)
        got[define] = np.array(c[F.name()](xy[:, 0], xy[:, 1]))
    assert got[None].tobytes() == got["GNC_LIBM_WRAPPERS"].tobytes()
    nan = np.isnan(vm)
    assert 10 < nan.sum() < nan.size and np.array_equal(np.isnan(got[None]), nan)
    assert got[None][~nan].tobytes() == vm[~nan].tobytes()
    assert np.isinf(vm).sum() >= 5 and (vm[~nan] == 0).sum() >= 3   # the edges are reached


def test_direct_libm_is_used_only_where_the_c_library_has_the_symbols(monkeypatch):
    """direct_libm_available agrees with the dynamic symbol table of libm (binutils' readelf, an
    independent reader), and with one name missing the source is left as it was, so a library
    can never fail to load for want of a compatibility symbol."""
    import ctypes.util
    import shutil
    import subprocess
    libm = ctypes.util.find_library("m")
    readelf = shutil.which("readelf")
    if libm and readelf:
        path = subprocess.run(["gcc", "-print-file-name=libm.so.6"], capture_output=True,
                              text=True).stdout.strip()
        if path and path != "libm.so.6":
            table = subprocess.run([readelf, "--dyn-syms", "-W", path], capture_output=True,
                                   text=True).stdout
            has = all(f"__{n}_finite@GLIBC_2.15" in table for n in codegen.DIRECT_LIBM)
            assert codegen.direct_libm_available() == has
    src = "#include <math.h>\ndouble f(double x) { return exp(x); }\n"
    monkeypatch.setitem(codegen._DIRECT_LIBM_FOUND, "pow", False)
    assert not codegen.direct_libm_available()
    assert codegen.direct_libm(src) == src
    assert codegen.direct_libm_available(("exp",)) == codegen._DIRECT_LIBM_FOUND["exp"]
    out = codegen.direct_libm(src, names=("exp",))
    assert (out != src) == codegen._DIRECT_LIBM_FOUND["exp"]
    assert "__pow_finite" not in out
