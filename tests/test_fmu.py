"""FMI 2.0 export checked by a real client (fmpy): validation, trajectories, parameters, bad input.

References of the numbers: gnc_sym.simulate of the same loop (the issue's yardstick: 1e-9 for
Co-Simulation, solver tolerance for Model Exchange), the closed form of a first-order lag, the
numeric design functions of gnc_sym (pd_gains) beside the CasADi expressions inside the FMU,
finite differences of fmi2GetDerivatives for the directional derivatives.
"""
import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Model, FMU2Slave, defaultCallbacks, fmi2CallbackFunctions,  # noqa: E402
                       fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu  # noqa: E402

from gnc_sym import cli, codegen, fmu  # noqa: E402
from gnc_sym import simulate as sim  # noqa: E402
from gnc_sym.derivations import fmu_targets as ft  # noqa: E402
from gnc_sym.derivations import ship_scenarios as sc  # noqa: E402
from gnc_sym.errors import OutputExistsError, ParameterError  # noqa: E402
from gnc_sym.guidance import WaypointManager  # noqa: E402
from gnc_sym.io import read_csv  # noqa: E402
from gnc_sym.model import Model  # noqa: E402
from gnc_sym.models import ship  # noqa: E402

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")

H = 0.1


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, cache):
    """Every target as CS and ME, and the plain ship model as CS (compiled once, private cache)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("GNC_SYM_CACHE", str(cache))
    d = tmp_path_factory.mktemp("fmus")
    out = {}
    for target in ft.TARGETS:
        system = ft.build(target)
        for kind in fmu.KINDS:
            path = d / f"{target}_{kind}.fmu"
            fmu.export_fmu(system, path, kind=kind)
            out[target, kind] = str(path)
    plant = fmu.FmuSystem.from_model(ship.path_following(), H, params={"U": 5.0}, name="ship")
    out["ship", "cs"] = str(d / "ship_cs.fmu")
    fmu.export_fmu(plant, out["ship", "cs"], kind="cs")
    out["ship", "me"] = str(d / "ship_me.fmu")
    fmu.export_fmu(plant, out["ship", "me"], kind="me")
    yield out
    mp.undo()


def _gnc_loop(steps, x0=None, params=None):
    """gnc_sym.simulate of the ship-waypoints loop (public API: closed_loop_step + simulate)."""
    P = sc.PARAMS
    v = {k: d[0] for k, d in P.items()}
    v.update(params or {})
    wn, Kp, Kd = sc.pd_gains(v["T"], v["K"], v["zeta"], v["omega_b"])
    wpm = WaypointManager(sc.WAYPOINTS, v["R"], cyclic=True, name="R")
    p = dict(v, Kp=Kp, Kd=Kd, delta_max=math.radians(v["delta_max_deg"]))
    step = sc.closed_loop_step(wpm, v["h"])
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 1.0]) if x0 is None else np.asarray(x0, float)
    return sim.simulate(step, dict(zip(sc.STATE_NAMES, x0)), steps,
                        params={n: p[n] for n in step.param_names}), p


# ------------------------------------------------------------------------------------ validation
def test_every_exported_fmu_passes_fmpy_validation(fmus):
    for key, path in fmus.items():
        assert validate_fmu(path) == [], key


def test_model_description_names_units_parameters_and_tool(fmus):
    md = read_model_description(fmus["ship-waypoints", "cs"])
    by = {v.name: v for v in md.modelVariables}
    assert md.generationTool.startswith("gnc_sym")
    assert md.guid.startswith("{") and len(md.guid) == 38
    for n in ("N", "E", "psi", "r", "delta", "waypoint"):
        assert by[n].causality == "output"
    for n in ("T", "K", "U", "Delta", "R", "zeta", "omega_b", "delta_max_deg"):
        assert by[n].causality == "parameter" and by[n].variability == "tunable"
        assert float(by[n].start) == sc.PARAMS[n][0]
    assert by["h"].variability == "fixed" and float(by["h"].start) == 0.1
    assert by["psi"].unit == "rad" and by["U"].unit == "m/s" and by["T"].description
    assert float(md.defaultExperiment.stopTime) == 2000.0 and float(md.defaultExperiment.stepSize) == 0.1
    md_me = read_model_description(fmus["ship-waypoints", "me"])
    assert [d.variable.name for d in md_me.derivatives] == ["der(N)", "der(E)", "der(psi)", "der(r)"]
    ap = {v.name: v for v in read_model_description(fmus["ship-autopilot", "cs"]).modelVariables}
    assert [n for n, v in ap.items() if v.causality == "input"] == [
        "N", "E", "psi", "r", "N_k", "E_k", "N_k1", "E_k1"]
    assert [n for n, v in ap.items() if v.causality == "output"] == ["delta"]


def test_unit_definitions_carry_si_base_units(tmp_path):
    """Every unit of the modelDescription is defined with its SI base exponents (FMI 2.0.4
    §2.2.2), read back by fmpy: by hand rad/s = rad¹ s⁻¹, m/s = m¹ s⁻¹, deg = rad¹ · π/180."""
    m = Model("units_demo")
    psi, U = m.state("psi", "rad"), m.state("x", "m")
    d = m.input("delta_deg", "deg")
    k = m.param("k", 0.5, "m/s")
    m.set_dynamics(psi=d * math.pi / 180, x=k)
    m.output("psi_dot", d * math.pi / 180, unit="rad/s")
    sys_ = fmu.FmuSystem.from_model(m, H, name="units_demo")
    xml = fmu.model_description(sys_, "me", "{00000000-0000-0000-0000-000000000000}")
    (tmp_path / "modelDescription.xml").write_text(xml)
    md = read_model_description(str(tmp_path / "modelDescription.xml"), validate=False)
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert {"rad", "m", "deg", "m/s", "rad/s"} <= set(units)
    assert (units["rad/s"].rad, units["rad/s"].s, units["rad/s"].m) == (1, -1, 0)
    assert (units["m/s"].m, units["m/s"].s, units["m/s"].factor) == (1, -1, 1.0)
    assert units["deg"].rad == 1 and units["deg"].factor == pytest.approx(math.pi / 180,
                                                                           rel=1e-15)
    by = {v.name: v for v in md.modelVariables}
    assert by["delta_deg"].unit == "deg" and by["k"].unit == "m/s"


def test_fmu_zip_carries_sources_that_build_elsewhere(fmus, tmp_path):
    d = extract(fmus["ship-waypoints", "cs"], str(tmp_path / "x"))
    src = tmp_path / "x" / "sources"
    names = {p.name for p in src.iterdir()}
    assert {"fmi2_wrapper.c", "ship_waypoints_casadi.c", "ship_waypoints_call.c",
            "gnc_model_config.h", "fmi2Functions.h", "Makefile"} <= names
    assert (tmp_path / "x" / "binaries" / "linux64" / "ship_waypoints.so").is_file()
    if shutil.which("make"):
        subprocess.run(["make", "-C", str(src)], check=True, capture_output=True)
        assert (src / "ship_waypoints.so").is_file()
    assert d


# ------------------------------------------------------------------------------------ trajectories
def test_cosimulation_equals_gnc_sym_over_2000_s(fmus):
    res = fmpy.simulate_fmu(fmus["ship-waypoints", "cs"], stop_time=2000.0, output_interval=H)
    ref, _ = _gnc_loop(20000)
    assert len(res) == 20001
    for n in ("N", "E", "psi", "r"):
        np.testing.assert_allclose(res[n], ref[n], rtol=0, atol=1e-9)
    # sampled states at t_k: the waypoint and rudder used over [t_k, t_k+1)
    np.testing.assert_allclose(res["waypoint"][:-1], ref.x[1:, 4], atol=0)
    np.testing.assert_allclose(res["delta"][:-1], ref.outputs["delta"], rtol=0, atol=1e-12)
    assert len(set(ref.x[:, 4])) == 4          # the run goes round every corner


def test_communication_step_larger_than_the_integration_step(fmus):
    """One doStep of 10 h runs 10 RK4 steps with the samples between: the same trajectory."""
    res = fmpy.simulate_fmu(fmus["ship-waypoints", "cs"], stop_time=600.0, output_interval=1.0)
    ref, _ = _gnc_loop(6000)
    for n in ("N", "E", "psi", "r"):
        np.testing.assert_allclose(res[n], ref[n][::10], rtol=0, atol=1e-9)


def test_model_exchange_equals_gnc_sym_to_solver_tolerance(fmus):
    res = fmpy.simulate_fmu(fmus["ship-waypoints", "me"], stop_time=600.0, output_interval=1.0,
                            relative_tolerance=1e-12, record_events=False)
    ref, _ = _gnc_loop(6000)
    for n in ("N", "E", "psi", "r"):
        scale = np.max(np.abs(ref[n]))
        assert np.max(np.abs(res[n] - ref[n][::10])) <= 1e-6 * scale, n
    assert np.max(np.abs(ref["psi"])) > 1.0      # the run turns the first corner


def test_plain_model_substeps_against_the_closed_form(tmp_path, private_cache):
    """T r' + r = K delta, delta constant: r(t) = K delta (1 - exp(-t/T)). Communication steps of
    0.25 s on h = 0.1 s (two RK4 steps and one of 0.05 s) and of 2 s."""
    m = Model("lag")
    r = m.state("r", "rad/s")
    delta = m.input("delta", "rad")
    T, K = m.param("T", 5.0, "s", "positive"), m.param("K", 0.3, "1/s", "nonzero")
    m.set_dynamics(r=(K * delta - r) / T)
    path = tmp_path / "lag.fmu"
    fmu.export_fmu(fmu.FmuSystem.from_model(m, 0.1), path)
    assert validate_fmu(str(path)) == []
    for dt in (0.25, 2.0):
        res = fmpy.simulate_fmu(str(path), stop_time=10.0, output_interval=dt,
                                start_values={"delta": 0.2, "T": 4.0})
        exact = 0.3 * 0.2 * (1 - np.exp(-res["time"] / 4.0))
        np.testing.assert_allclose(res["r"], exact, rtol=0, atol=1e-9)


def test_start_values_equal_the_same_set_in_gnc_sym_simulate(fmus, tmp_path, capsys):
    sets = {"U": 8.0, "T": 30.0, "R": 150.0, "omega_b": 0.25, "Delta": 80.0}
    csv = tmp_path / "track.csv"
    argv = ["simulate", "ship-waypoints", "--steps", "3000", "--out", str(csv)]
    for k, v in sets.items():
        argv += ["--set", f"{k}={v}"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    data, csv_units = read_csv(csv)                 # the header carries the units: N [m], ...
    assert csv_units["N"] == "m" and csv_units["psi"] == "rad" and csv_units["t"] == "s"
    res = fmpy.simulate_fmu(fmus["ship-waypoints", "cs"], stop_time=300.0, output_interval=H,
                            start_values=sets)
    for n in ("N", "E", "psi", "r"):
        np.testing.assert_allclose(res[n], data[n], rtol=0, atol=1e-9)
    default = fmpy.simulate_fmu(fmus["ship-waypoints", "cs"], stop_time=300.0, output_interval=H)
    assert np.max(np.abs(default["N"] - res["N"])) > 100      # the parameters did change the run


def test_uav_altitude_cosimulation_equals_gnc_sym(fmus):
    from gnc_sym.derivations import problem2 as p2

    res = fmpy.simulate_fmu(fmus["uav-altitude", "cs"], stop_time=2.0, output_interval=0.02)
    ref = p2.run_altitude_step(steps=100)["result"]
    for n in ref.names:
        np.testing.assert_allclose(res[n], ref[n], rtol=0, atol=1e-9 * max(1, np.abs(ref[n]).max()))
    assert ref["h"][-1] != ref["h"][0]


def test_uav_model_exchange_equals_fine_cosimulation(fmus):
    """ME (CVode) against CS with dt = 2 ms set through start values (ten RK4 steps per 20 ms
    communication step): both converge to the same solution; at dt = 20 ms the difference is
    RK4's own error (the pitch loop is fast)."""
    me = fmpy.simulate_fmu(fmus["uav-altitude", "me"], stop_time=2.0, output_interval=0.02,
                           relative_tolerance=1e-12, record_events=False)
    cs = fmpy.simulate_fmu(fmus["uav-altitude", "cs"], stop_time=2.0, output_interval=0.02,
                           start_values={"dt": 0.002})
    for n in ("h", "u", "w", "theta", "q", "xi_V", "h_ref"):
        scale = max(1e-3, np.max(np.abs(cs[n])))
        assert np.max(np.abs(me[n] - cs[n])) <= 1e-6 * scale, n
    assert np.max(np.abs(cs["delta_e"] - cs["delta_e"][0])) > 1e-3     # the loop is acting


def test_autopilot_fmu_is_the_python_law(fmus):
    """Feed-through FMU (CS and ME) against ship_scenarios.autopilot_law with numeric gains."""
    P = {k: v[0] for k, v in sc.PARAMS.items()}
    case = {"N": 1990.0, "E": 20.0, "psi": 1.5, "r": 0.02, "N_k": 2000.0, "E_k": 0.0,
            "N_k1": 2000.0, "E_k1": 2000.0}
    sets = {"T": 30.0, "omega_b": 0.2}
    _wn, Kp, Kd = sc.pd_gains(30.0, P["K"], P["zeta"], 0.2)
    want = sc.autopilot_law([case[n] for n in ("N", "E", "psi", "r")], (2000.0, 0.0),
                            (2000.0, 2000.0), Kp, Kd, P["Delta"], math.radians(35.0))[0]
    for kind in fmu.KINDS:
        res = fmpy.simulate_fmu(fmus["ship-autopilot", kind], stop_time=0.2, output_interval=H,
                                start_values={**case, **sets})
        assert res["delta"][-1] == pytest.approx(want, abs=1e-13)


def test_gain_expressions_equal_the_numeric_design():
    import casadi as ca

    T, K, z, w = (ca.SX.sym(n) for n in ("T", "K", "zeta", "omega_b"))
    f = ca.Function("g", [T, K, z, w], list(ft.pd_gains_expr(T, K, z, w)))
    for args in ((22.0, 0.1, 1.0, 0.3), (40.0, -0.05, 0.5, 0.1), (10.0, 0.2, 3.0, 1.0)):
        got = [float(v) for v in f(*args)]
        assert got == pytest.approx(list(sc.pd_gains(*args)), rel=1e-14)


# ------------------------------------------------------------------------------------ two FMUs
class _Slave:
    def __init__(self, path, name, start=None):
        md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.f.instantiate()
        self.f.setupExperiment(startTime=0.0)
        self.f.enterInitializationMode()
        if start:
            self.set(start)
        self.f.exitInitializationMode()

    def set(self, values):
        self.f.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, names):
        return self.f.getReal([self.vr[k] for k in names])

    def close(self):
        self.f.terminate()
        self.f.freeInstance()


def _cosimulate(fmus, H_comm, T_end, x0):
    """Master loop: ship FMU and autopilot FMU, the waypoint switch in the master, both sampled
    every H_comm; the ship integrates with h = 0.1 inside."""
    wpm = WaypointManager(sc.WAYPOINTS, 100.0, cyclic=True, name="R")
    ship_fmu = _Slave(fmus["ship", "cs"], "ship", dict(zip(("N", "E", "psi", "r"), x0)))
    ap = _Slave(fmus["ship-autopilot", "cs"], "autopilot")
    k, t, out = 1.0, 0.0, []
    n = int(round(T_end / H_comm))
    try:
        for i in range(n):
            y = ship_fmu.get(["N", "E", "psi", "r"])
            out.append(y)
            k = wpm.update(k, y[0], y[1])
            a, b = wpm.segment(k)
            ap.set(dict(zip(("N", "E", "psi", "r"), y)) | {"N_k": a[0], "E_k": a[1],
                                                           "N_k1": b[0], "E_k1": b[1]})
            ship_fmu.set({"delta": ap.get(["delta"])[0]})
            ship_fmu.f.doStep(currentCommunicationPoint=t, communicationStepSize=H_comm)
            t = (i + 1) * H_comm
        out.append(ship_fmu.get(["N", "E", "psi", "r"]))
    finally:
        ship_fmu.close()
        ap.close()
    return np.array(out)


def test_cosimulation_of_autopilot_and_ship_fmus_reproduces_the_loop(fmus):
    x0 = [0.0, 60.0, 0.4, 0.0]
    ref, _ = _gnc_loop(3000, x0=x0 + [1.0])
    X_ref = ref.x[:, :4]
    # communication step = h: the master holds delta exactly as the monolithic loop: rounding only
    X1 = _cosimulate(fmus, H, 100.0, x0)
    np.testing.assert_allclose(X1, X_ref[:1001], rtol=0, atol=1e-9)
    # A communication step H > h samples the autopilot every H: the co-simulation error against
    # the h = 0.1 s loop is the sampling error, which the monolithic loop sampled at H predicts
    # (left over: only RK4 with step H against H/h steps of 0.1 s inside the ship FMU).
    for Hc in (0.5, 1.0):
        X = _cosimulate(fmus, Hc, 300.0, x0)
        ref_H, _ = _gnc_loop(int(round(300.0 / Hc)), x0=x0 + [1.0], params={"h": Hc})
        cosim_error = np.max(np.abs(X[:, :2] - X_ref[:: int(round(Hc / H)), :2]))
        assert cosim_error > 1.0                                     # metres: a real effect
        assert np.max(np.abs(X[:, :2] - ref_H.x[:, :2])) < 1e-4      # and it is the predicted one


# ------------------------------------------------------------------------------------ bad input
class _Logged:
    """An FMU2 instance whose log messages are collected."""

    def __init__(self, path, cls=FMU2Slave):
        self.messages = []

        def log(env, name, status, category, message):
            self.messages.append((status, message.decode()))

        self._log = fmi2CallbackLoggerTYPE(log)
        cb = fmi2CallbackFunctions()
        cb.logger = self._log
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        self.cb = cb
        md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        ident = (md.coSimulation or md.modelExchange).modelIdentifier
        self.f = cls(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=ident,
                     instanceName="t")
        self.f.instantiate(callbacks=cb)

    def last(self):
        return self.messages[-1][1] if self.messages else ""


def test_out_of_domain_parameter_through_fmi_is_an_error_naming_it(fmus):
    c = _Logged(fmus["ship-waypoints", "cs"])
    f = c.f
    with pytest.raises(FMICallException):
        f.setReal([c.vr["T"]], [-1.0])
    assert "'T'" in c.last() and "> 0" in c.last()
    with pytest.raises(FMICallException):
        f.setReal([c.vr["U"]], [float("nan")])
    assert "'U'" in c.last() and "finite" in c.last()
    with pytest.raises(FMICallException):
        f.setReal([c.vr["K"]], [0.0])
    assert "'K'" in c.last()
    with pytest.raises(FMICallException):
        f.setReal([10_000], [1.0])
    with pytest.raises(FMICallException):       # not initialized yet
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
    # a rule across parameters (R shorter than every leg) is checked at the end of initialization
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([c.vr["R"]], [2500.0])
    with pytest.raises(FMICallException):
        f.exitInitializationMode()
    assert "'R'" in c.last() and "leg" in c.last()
    f.setReal([c.vr["R"]], [100.0])
    f.exitInitializationMode()
    f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
    with pytest.raises(FMICallException):       # h is fixed once initialized
        f.setReal([c.vr["h"]], [0.05])
    assert "'h'" in c.last()
    with pytest.raises(FMICallException):       # tunable, but not the design's rule
        f.setReal([c.vr["zeta"]], [0.1])
        f.doStep(currentCommunicationPoint=0.1, communicationStepSize=0.1)
    assert "'zeta'" in c.last()
    with pytest.raises(FMICallException):       # not a multiple of the sample step
        f.setReal([c.vr["zeta"]], [1.0])
        f.doStep(currentCommunicationPoint=0.1, communicationStepSize=0.15)
    f.terminate()
    f.freeInstance()


def test_nan_inside_a_step_is_an_error_not_a_crash(fmus):
    c = _Logged(fmus["ship", "cs"])
    f = c.f
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([c.vr["r"]], [1e308])             # finite, but RK4's stages overflow to Inf
    f.exitInitializationMode()
    f.setReal([c.vr["delta"]], [1e308])
    with pytest.raises(FMICallException):
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
    assert "NaN/Inf" in c.last()
    f.freeInstance()


def test_directional_derivatives_against_finite_differences(fmus):
    c = _Logged(fmus["ship", "me"], cls=FMU2Model)
    f = c.f
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    x = np.array([10.0, -5.0, 0.7, 0.02])
    f.setContinuousStates((ctypes.c_double * 4)(*x), 4)
    f.setReal([c.vr["delta"]], [0.1])
    der = [c.vr[f"der({n})"] for n in ("N", "E", "psi", "r")]
    for known in ("psi", "r", "delta"):
        got = np.array(f.getDirectionalDerivative(der, [c.vr[known]], [1.0]))
        eps = 1e-6
        vals = []
        for s in (+1, -1):
            if known == "delta":
                f.setReal([c.vr["delta"]], [0.1 + s * eps])
                f.setContinuousStates((ctypes.c_double * 4)(*x), 4)
            else:
                xx = x.copy()
                xx[["N", "E", "psi", "r"].index(known)] += s * eps
                f.setContinuousStates((ctypes.c_double * 4)(*xx), 4)
                f.setReal([c.vr["delta"]], [0.1])
            vals.append(np.array(f.getReal(der)))
        f.setContinuousStates((ctypes.c_double * 4)(*x), 4)
        f.setReal([c.vr["delta"]], [0.1])
        fd = (vals[0] - vals[1]) / (2 * eps)
        np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-8)
    f.freeInstance()


def test_export_refusals_come_before_any_write(tmp_path, private_cache):
    system = ft.build("ship-autopilot")
    with pytest.raises(ParameterError, match="'kind'"):
        fmu.export_fmu(system, tmp_path / "a.fmu", kind="xx")
    with pytest.raises(ParameterError, match="'out'"):
        fmu.export_fmu(system, tmp_path / "missing" / "a.fmu")
    with pytest.raises(ParameterError, match="'out'"):
        fmu.export_fmu(system, tmp_path / "a.zip")
    with pytest.raises(ParameterError, match="'T'"):
        fmu.export_fmu(system, tmp_path / "a.fmu", params={"T": -3})
    with pytest.raises(ParameterError, match="'Q'"):
        fmu.export_fmu(system, tmp_path / "a.fmu", params={"Q": 1})
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "a.fmu").write_text("keep")
    with pytest.raises(OutputExistsError):
        fmu.export_fmu(system, tmp_path / "a.fmu")
    assert (tmp_path / "a.fmu").read_text() == "keep"
    fmu.export_fmu(system, tmp_path / "a.fmu", force=True)
    assert validate_fmu(str(tmp_path / "a.fmu")) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.fmu"]   # no temporary left


@pytest.mark.parametrize("argv, needle", [
    (["fmu", "mariner-x", "--out", "{d}/a.fmu"], "'target'"),
    (["fmu", "ship-waypoints", "--out", "{d}/no/a.fmu"], "'out'"),
    (["fmu", "ship-waypoints", "--out", "{d}/a.fmu", "--set", "T=-1"], "'T'"),
    (["fmu", "ship-waypoints", "--out", "{d}/a.fmu", "--set", "R=5000"], "'R'"),
    (["fmu", "uav-altitude", "--out", "{d}/a.fmu", "--set", "k1=0"], "'k1'"),
    (["fmu", "ship-waypoints", "--out", "{d}/a.fmu", "--kind", "dae"], "'kind'"),
])
def test_cli_fmu_refuses_with_one_line_and_writes_nothing(argv, needle, tmp_path, capsys,
                                                          private_cache):
    argv = [a.format(d=tmp_path) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert list(tmp_path.iterdir()) == []


def test_cli_fmu_writes_and_refuses_to_overwrite(tmp_path, capsys, private_cache):
    out = tmp_path / "ap.fmu"
    assert cli.main(["fmu", "ship-autopilot", "--out", str(out), "--set", "T=30"]) == 0
    assert validate_fmu(str(out)) == []
    by = {v.name: v for v in read_model_description(str(out)).modelVariables}
    assert float(by["T"].start) == 30.0
    before = out.read_bytes()
    assert cli.main(["fmu", "ship-autopilot", "--out", str(out)]) == 2
    assert out.read_bytes() == before
    assert cli.main(["fmu", "ship-autopilot", "--out", str(out), "--force", "--kind", "me"]) == 0
    assert read_model_description(str(out)).modelExchange is not None


# ------------------------------------------------------------------------------------ struct API
@pytest.mark.skipif(not shutil.which("make"), reason="needs make")
def test_struct_api_builds_pedantic_and_matches_python(tmp_path, private_cache):
    out = tmp_path / "api"
    files = ft.export_autopilot_struct(out)
    assert {"ship_autopilot_api.h", "ship_autopilot_api.c", "test_ship_autopilot.c",
            "Makefile"} <= {f.rsplit("/", 1)[1] for f in files}
    header = (out / "ship_autopilot_api.h").read_text()
    for sym in ("ship_autopilot_in", "ship_autopilot_out", "ship_autopilot_params",
                "ship_autopilot_params_default", "ship_autopilot_step"):
        assert sym in header
    assert "malloc" not in (out / "ship_autopilot_api.c").read_text()
    assert "-pedantic" in (out / "Makefile").read_text()
    proc = subprocess.run(["make", "-C", str(out), "check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 failures" in proc.stdout and "cases" in proc.stdout
    with pytest.raises(OutputExistsError):
        ft.export_autopilot_struct(out)


# ------------------------------------------------------------------------------------ bench
def test_bench_fmu_ship_gives_the_contract_and_the_ratio(private_cache):
    from gnc_sym.derivations import fmu_bench

    b = fmu_bench.bench(steps=500)
    assert set(b["ns_per_step"]) == {"generated_c", "casadi_vm", "numpy_loop"}
    assert b["steps"] == 500 and b["dt"] == 0.1
    # the ratio is a measurement (no timing asserts): it exists and is a positive number
    assert math.isfinite(b["ratio_fmu_vs_generated_c"]) and b["ratio_fmu_vs_generated_c"] > 0
    ref, _ = _gnc_loop(500)
    assert b["final_state"]["N"] == pytest.approx(ref["N"][-1], abs=1e-9)
    assert b["max_final_difference"] <= 1e-9


def test_simulate_fmu_ship_writes_the_fmu_trajectory(tmp_path, capsys, private_cache):
    csv = tmp_path / "f.csv"
    assert cli.main(["simulate", "fmu-ship", "--steps", "300", "--set", "U=7", "--out",
                     str(csv)]) == 0
    data, _units = read_csv(csv)
    ref, _ = _gnc_loop(300, params={"U": 7.0})
    np.testing.assert_allclose(data["N"], ref["N"], rtol=0, atol=1e-9)
    assert cli.main(["simulate", "fmu-ship", "--steps", "300", "--out", str(csv)]) == 2


def test_mariner_fmu_validates_and_equals_gnc_sym(tmp_path):
    """The Mariner target: fmpy finds no problem, and a Co-Simulation run with a constant rudder
    command equals gnc_sym.simulate of the same model and step (RK4, h = 0.1 s) to 1e-9."""
    from gnc_sym.models.mariner import mariner
    path = tmp_path / "mariner.fmu"
    assert cli.main(["fmu", "mariner", "--out", str(path)]) == 0
    assert validate_fmu(str(path)) == []
    from fmpy import simulate_fmu
    r = simulate_fmu(str(path), stop_time=60.0, output_interval=0.1,
                     start_values={"delta_c": 0.1})
    m = mariner()
    ref = sim.simulate(m.step(0.1), dict.fromkeys(m.state_names, 0.0), 600,
                       inputs={"delta_c": np.full(600, 0.1)})
    for n in ("N", "E", "psi", "delta"):
        np.testing.assert_allclose(r[n][-1], ref[n][-1], rtol=1e-9, atol=1e-9)
    assert ref["psi"][-1] > 0   # positive rudder: a starboard turn


def test_a_loop_composed_by_name_exports_with_its_update_and_held_command(tmp_path):
    """FmuSystem.from_model on the ship-waypoints loop Model (interconnect of the ship, the LOS
    guidance with its waypoint update and the PD autopilot, delta held): fmpy validates it and
    its Co-Simulation equals gnc_sym.simulate of Model.step with the same hold to 1e-9."""
    from fmpy import simulate_fmu
    P = sc._resolve(None)
    wpm = sc._waypoint_manager(P)
    loop = sc.mission_loop(wpm, outputs=["delta"])
    params = sc._loop_params(P)
    x0 = dict(zip(sc.STATE_NAMES, (0.0, 0.0, 0.0, 0.0, 1.0)))
    system = fmu.FmuSystem.from_model(loop, P["h"], x0=x0, params=params, hold=["delta"],
                                      name="ship_loop_generic")
    path = tmp_path / "loop.fmu"
    fmu.export_fmu(system, path)
    assert validate_fmu(str(path)) == []
    steps = 6000   # 600 s at 5 m/s: past the first switch (about 1900 m along the first leg)
    r = simulate_fmu(str(path), stop_time=steps * P["h"], output_interval=P["h"])
    ref = sim.simulate(loop.step(P["h"], hold=["delta"]), x0, steps, params=params)
    for n in ("N", "E", "psi", "r", "waypoint"):
        np.testing.assert_allclose(r[n][-1], ref[n][-1], rtol=1e-9, atol=1e-9)
    assert ref["waypoint"][-1] != 1.0   # the run switched waypoints


# ------------------------------------------------------------------------------------ hosts kept safe
# (issue 23, class 5): an FMU refuses, with a log message, what would hang its host

def _initialised(path, sets=()):
    c = _Logged(path)
    c.f.setupExperiment(startTime=0.0)
    for name, v in sets:
        c.f.setReal([c.vr[name]], [v])
    c.f.enterInitializationMode()
    c.f.exitInitializationMode()
    return c


@pytest.mark.parametrize("H", [1e9, 1e11, float("inf"), float("nan"), 0.0, -0.1])
def test_do_step_too_long_or_not_positive_is_an_error_at_once(fmus, H):
    c = _initialised(fmus["ship-waypoints", "cs"])
    with pytest.raises(FMICallException):
        c.f.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
    msg = c.last()
    assert "fmi2DoStep" in msg and ("internal steps" in msg or "finite number > 0" in msg), msg
    c.f.freeInstance()


def test_a_start_step_of_1e_9_cannot_hang_do_step(fmus):
    """h = 1e-9 s set as a start value: one communication step of 0.1 s would be 1e8 RK4 steps;
    refused with the count and the bound instead (the mariner FMU likewise)."""
    for target in ("ship-waypoints", "mariner"):
        c = _Logged(fmus[target, "cs"])
        c.f.setupExperiment(startTime=0.0)
        c.f.setReal([c.vr["h"]], [1e-9])
        c.f.enterInitializationMode()
        c.f.exitInitializationMode()
        with pytest.raises(FMICallException):
            c.f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
        assert "1e+08 internal steps" in c.last() and "at most 10000000" in c.last()
        c.f.freeInstance()


@pytest.mark.parametrize("name,value", [("T", 1e300), ("U", 1e300), ("K", 1e-300)])
def test_start_values_outside_their_ranges_are_refused_at_enter_initialization(fmus, name,
                                                                                value):
    c = _Logged(fmus["ship-waypoints", "cs"])
    c.f.setupExperiment(startTime=0.0)
    c.f.setReal([c.vr[name]], [value])
    with pytest.raises(FMICallException):
        c.f.enterInitializationMode()
    assert f"'{name}'" in c.last() and "must satisfy" in c.last()
    c.f.freeInstance()


def test_out_of_range_value_references_are_errors(fmus):
    c = _initialised(fmus["ship-waypoints", "cs"])
    n = max(c.vr.values()) + 1
    for vr in (n, n + 1000, 2 ** 31):
        with pytest.raises(FMICallException):
            c.f.getReal([vr])
        assert "unknown value reference" in c.last()
        with pytest.raises(FMICallException):
            c.f.setReal([vr], [1.0])
    c.f.freeInstance()


@pytest.mark.parametrize("sets,name", [(["h=1e-9"], "h"), (["T=1e300"], "T"),
                                       (["U=1e300"], "U")])
def test_cli_fmu_refuses_what_simulate_refuses(sets, name, tmp_path, capsys, private_cache):
    out = tmp_path / "x.fmu"
    for argv in (["fmu", "ship-waypoints", "--out", str(out)], ["simulate", "ship-waypoints"]):
        rc = cli.main([*argv, *[a for s in sets for a in ("--set", s)]])
        err = capsys.readouterr().err
        assert rc == 2 and f"'{name}'" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


# ------------------------------------------------------------------ inputs with sampled states
def _counter_model():
    """x' = z (z held between samples), z+ = z + u - k x at every sample (a discrete integrator
    of u - k x), output y = x^2 u + sin(u) + z x: an input, a continuous and a sampled state."""
    import casadi as ca

    m = Model("counter")
    x = m.state("x", "m")
    z = m.state("z", "m/s")
    u = m.input("u", "m/s")
    k = m.param("k", 0.5, "1/s", "positive")
    m.set_dynamics(x=z, z=0 * z)
    m.set_update(z=z + u - k * x)
    m.output("y", x**2 * u + ca.sin(u) + z * x)
    return m


def _counter_reference(x0, z0, u, k, h, n):
    """The same sampled-data loop by hand: z_j = z_{j-1} + u - k x_j at t_j (z_{-1} = z0, the
    start value), x_{j+1} = x_j + h z_j (exact: z is constant over the step)."""
    x, z = [x0], []
    zz = z0
    for j in range(n + 1):
        zz = zz + u - k * x[j]
        z.append(zz)
        x.append(x[j] + h * zz)
    x, z = np.array(x[:n + 1]), np.array(z)
    return x, z, x**2 * u + np.sin(u) + z * x


@pytest.fixture(scope="module")
def counter_fmus(tmp_path_factory, cache):
    """The counter exported with h = 0.25 s set through export_fmu(params=...) (its own default
    is 0.1 s), as Co-Simulation and Model Exchange."""
    mp = pytest.MonkeyPatch()
    mp.setenv("GNC_SYM_CACHE", str(cache))
    d = tmp_path_factory.mktemp("counter")
    system = fmu.FmuSystem.from_model(_counter_model(), 0.1, name="counter")
    out = {}
    for kind in fmu.KINDS:
        out[kind] = str(d / f"counter_{kind}.fmu")
        fmu.export_fmu(system, out[kind], kind=kind, params={"h": 0.25, "k": 0.4})
    yield out
    mp.undo()


def test_export_params_set_the_step_and_parameter_start_values(counter_fmus):
    for kind, path in counter_fmus.items():
        assert validate_fmu(path) == [], kind
        md = {v.name: v for v in read_model_description(path).modelVariables}
        assert float(md["h"].start) == 0.25 and float(md["k"].start) == 0.4
        assert md["z"].causality == "output" and md["u"].causality == "input"


def test_cosimulation_with_inputs_and_sampled_states_from_their_start_values(counter_fmus):
    """Start values of the input, the continuous and the sampled state (and k) all reach the run;
    the FMU's h is the exported 0.25 s (a communication step of 0.25 s is one RK4 step)."""
    start = {"x": 1.5, "z": -0.75, "u": 0.3, "k": 0.6}
    res = fmpy.simulate_fmu(counter_fmus["cs"], stop_time=5.0, output_interval=0.25,
                            start_values=start)
    x, z, y = _counter_reference(1.5, -0.75, 0.3, 0.6, 0.25, 20)
    np.testing.assert_allclose(res["time"], 0.25 * np.arange(21), atol=1e-12)
    np.testing.assert_allclose(res["x"], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["z"], z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["y"], y, rtol=0, atol=1e-11)
    # with the exported defaults (x = z = u = 0, k = 0.4) nothing moves
    still = fmpy.simulate_fmu(counter_fmus["cs"], stop_time=1.0, output_interval=0.25)
    assert np.all(still["x"] == 0.0) and np.all(still["z"] == 0.0)


def test_model_exchange_samples_at_t0_plus_k_h_and_reports_the_next_event(counter_fmus):
    """Started at t0 = 1 s with h = 0.25 s: the sample at t0 says the next event is at 1.25 s, the
    one at 1.25 s says 1.5 s; each sample is z+ = z + u - k x with the state set at that time."""
    c = _Logged(counter_fmus["me"], cls=FMU2Model)
    f, vr = c.f, c.vr
    f.setupExperiment(startTime=1.0)
    f.enterInitializationMode()
    f.setReal([vr["x"], vr["z"], vr["u"]], [2.0, 0.5, 0.1])
    f.exitInitializationMode()
    info = f.newDiscreteStates()
    assert info[4] is True and info[5] == pytest.approx(1.25, abs=1e-12)
    assert f.getReal([vr["z"]])[0] == pytest.approx(0.5 + 0.1 - 0.4 * 2.0, abs=1e-15)
    f.enterContinuousTimeMode()
    dx = (ctypes.c_double * 1)()
    f.getDerivatives(dx, 1)
    assert dx[0] == pytest.approx(-0.2, abs=1e-15)        # x' = z, held
    f.setTime(1.25)
    f.setContinuousStates((ctypes.c_double * 1)(1.95), 1)
    f.enterEventMode()
    info = f.newDiscreteStates()
    assert info[4] is True and info[5] == pytest.approx(1.5, abs=1e-12)
    assert f.getReal([vr["z"]])[0] == pytest.approx(-0.2 + 0.1 - 0.4 * 1.95, abs=1e-15)
    f.enterContinuousTimeMode()
    f.terminate()
    f.freeInstance()


def test_directional_derivatives_of_outputs_and_states(counter_fmus):
    """d(y, der(x))/d(x, u) by fmi2GetDirectionalDerivative against the closed form
    dy/dx = 2 x u + z, dy/du = x^2 + cos u, d(der x)/d(x, u) = 0, and central differences of y."""
    c = _Logged(counter_fmus["me"], cls=FMU2Model)
    f, vr = c.f, c.vr
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([vr["z"]], [0.7])
    f.exitInitializationMode()
    f.newDiscreteStates()                          # z = 0.7 + 0 - 0.4 * 0
    f.enterContinuousTimeMode()
    x, u, z = 1.3, 0.4, 0.7
    f.setContinuousStates((ctypes.c_double * 1)(x), 1)
    f.setReal([vr["u"]], [u])
    unknown = [vr["y"], vr["der(x)"]]
    dx = f.getDirectionalDerivative(unknown, [vr["x"]], [1.0])
    du = f.getDirectionalDerivative(unknown, [vr["u"]], [1.0])
    np.testing.assert_allclose(dx, [2 * x * u + z, 0.0], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(du, [x**2 + math.cos(u), 0.0], rtol=1e-14, atol=1e-15)
    both = f.getDirectionalDerivative(unknown, [vr["x"], vr["u"]], [0.5, -2.0])
    np.testing.assert_allclose(both, [0.5 * (2 * x * u + z) - 2.0 * (x**2 + math.cos(u)), 0.0],
                               rtol=1e-13, atol=1e-15)
    eps = 1e-6
    for name, base in (("x", x), ("u", u)):
        vals = []
        for s in (1, -1):
            if name == "x":
                f.setContinuousStates((ctypes.c_double * 1)(x + s * eps), 1)
            else:
                f.setReal([vr["u"]], [u + s * eps])
            vals.append(f.getReal([vr["y"]])[0])
        f.setContinuousStates((ctypes.c_double * 1)(x), 1)
        f.setReal([vr["u"]], [u])
        got = f.getDirectionalDerivative([vr["y"]], [vr[name]], [1.0])[0]
        assert got == pytest.approx((vals[0] - vals[1]) / (2 * eps), rel=1e-7)
    f.terminate()
    f.freeInstance()
