"""Problem 2 (UAV altitude backstepping) against independent hand derivations and numbers."""
import subprocess
import shutil

import numpy as np
import pytest
import sympy as sp

from gnc_sym.derivations import problem2 as P2
from gnc_sym.derivations import problem2_report as P2r
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.io import to_jsonable

h, h_d, u, w, theta, q, k1, k2, z1, z2, alpha1, alpha1_dot, f, b = sp.symbols(
    "h h_d u w theta q k1 k2 z1 z2 alpha1 alpha1_dot f b")


@pytest.fixture(scope="module")
def res():
    return P2.solve()


def test_contract_keys_and_json(res):
    assert set(res) == {"2a", "2b", "2c", "2d", "2e", "2f", "params"}
    j = to_jsonable(res)
    for key in ("assumptions", "h_dot", "theta_dot"):
        assert key in j["2a"]
    for key in ("virtual_control", "z1", "alpha1", "delta_e", "V_dot", "trim"):
        assert key in j["2b"]
    assert set(j["2b"]["trim"]) >= {"alpha", "theta", "delta_e", "delta_t"}
    for key in ("equilibrium", "A_z", "stability", "P", "decay_rate"):
        assert key in j["2d"]
    assert {"signals", "sensors"} <= set(j["2e"])
    assert j["2f"]["robust"] is False
    assert j["params"] == {"Va": 35.0, "h_d": 150.0, "k1": 0.5, "k2": 2.0}
    # expressions parse back with sympify, in the contract symbols
    assert sp.sympify(j["2a"]["h_dot"]) == u * theta - w


def test_2a_reduction(res):
    assert sp.simplify(res["2a"]["h_dot"] - (u * theta - w)) == 0
    assert sp.simplify(res["2a"]["theta_dot"] - q) == 0
    text = " ".join(res["2a"]["assumptions"])
    assert "phi*v" in text and "phi*r" in text  # ERRATA 15: the dropped first-order products
    v, phi, r = sp.symbols("v phi r")
    assert sp.expand(res["2a"]["first_order"]["h_dot"] - (u * theta - v * phi - w)) == 0
    assert sp.expand(res["2a"]["first_order"]["theta_dot"] - (q - r * phi)) == 0


def test_2b_law(res):
    b2 = res["2b"]
    assert b2["virtual_control"] == "w"
    assert b2["contains_delta_e"] == {"u": True, "theta": False, "w": True}
    assert sp.sympify(str(b2["z1"])) == h - h_d                      # ERRATA 16
    assert sp.expand(sp.sympify(str(b2["alpha1"])) - (-k1 * z1 - u * theta)) == 0
    law = sp.sympify(str(b2["delta_e"]))
    assert sp.simplify(law - (z1 + k2 * z2 - alpha1_dot - f) / b) == 0
    # the exam's eq. (19) is the same law
    assert sp.simplify(law - (-1 / b) * (-k2 * z2 - z1 + alpha1_dot + f)) == 0
    assert sp.sympify(str(b2["V_dot"])) == -k1 * z1 ** 2 - k2 * z2 ** 2
    assert b2["V_dot_verified"] is True
    assert b2["trim"]["residual"] < 1e-10


def test_vdot_identity_by_hand():
    """Independent: substitute the law into the reduced model and differentiate V by hand."""
    de = sp.Symbol("delta_e")
    Z1 = h - h_d
    A1 = -k1 * Z1 - u * theta
    Z2 = -w - A1
    hdot, thetadot, udot = u * theta - w, q, 0
    A1dot = sp.diff(A1, h) * hdot + sp.diff(A1, theta) * thetadot + sp.diff(A1, u) * udot
    law = (Z1 + k2 * Z2 - A1dot - f) / b
    wdot = f + b * law
    Vdot = Z1 * hdot + Z2 * (-wdot - A1dot)
    assert sp.simplify(Vdot - (-k1 * Z1 ** 2 - k2 * Z2 ** 2)) == 0
    # and the derivation's law is this one
    d = P2.backstepping_design()
    got = d["delta_e"].subs({alpha1_dot: A1dot}).subs({z2: Z2}).subs({z1: Z1})
    assert sp.simplify(got - law) == 0
    assert d["V_dot_verified_states"] is True
    assert de not in got.free_symbols


def test_2c_alpha1_dot(res):
    got = sp.sympify(str(res["2c"]["alpha1_dot"]))
    assert sp.expand(got - (-k1 * (u * theta - w) - u * q)) == 0
    assert res["2c"]["equals_hand_result"] is True


@pytest.mark.parametrize("g1,g2", [(0.5, 2.0), (1.0, 1.0), (3.0, 0.2), (0.1, 5.0)])
def test_2d_Az_eigenvalues_and_certificate(g1, g2):
    ez = P2.error_dynamics(g1, g2)
    np.testing.assert_allclose(ez["A_z"], [[-g1, 1.0], [-1.0, -g2]], atol=0)
    disc = complex((g1 - g2) ** 2 - 4) ** 0.5
    closed = np.array([(-(g1 + g2) + disc) / 2, (-(g1 + g2) - disc) / 2])
    got = ez["eigenvalues"]
    np.testing.assert_allclose(sorted(got, key=lambda z: (z.real, z.imag)),
                               sorted(closed, key=lambda z: (z.real, z.imag)), atol=1e-12)
    Pm, lam, A = ez["P"], ez["decay_rate"], ez["A_z"]
    assert np.linalg.eigvalsh(Pm).min() > 0
    assert np.linalg.eigvalsh(A.T @ Pm + Pm @ A + 2 * lam * Pm).max() <= 1e-6 * np.abs(Pm).max()
    assert lam == pytest.approx(-closed.real.max(), rel=2e-3)


def test_2d_equilibrium_and_internal_dynamics(res):
    d = res["2d"]
    assert d["equilibrium"] == [0.0, 0.0]
    assert "ERRATA 17" in " ".join(d["not_covered"])
    assert d["pitch_mode"].real < 0 and d["pitch_damping"] < 0.1  # lightly damped, not in V
    assert d["certificate_verified"]


def test_2e_signals(res):
    assert set(res["2e"]["signals"]) == {"h", "h_d", "u", "v", "w", "phi", "theta", "p", "q"}
    # each signal read by the law mapped to the instrument that measures it (by hand, from the
    # physics: altitude from an altimeter, body rates from gyros, attitude from an AHRS/INS, body
    # velocities from INS/GNSS or air data), the reference named as not measured
    expected = {"h": "altimeter", "h_d": "not measured", "u": "velocity", "v": "velocity",
                "w": "velocity", "phi": "attitude", "theta": "attitude", "p": "gyro", "q": "gyro"}
    sensors = res["2e"]["sensors"]
    for sig, word in expected.items():
        assert word in sensors[sig], (sig, sensors[sig])
    # r is not read (the law never touches the yaw rate), and airspeed needs air data with wind
    assert "r" not in sensors and "r" in res["2e"]["not_read"]
    air = [v for k, v in sensors.items() if k not in expected]
    assert len(air) == 1 and "pitot" in air[0]


def test_2f_monte_carlo(res):
    mc = res["2f"]
    assert mc["runs"] >= 1000 and mc["backend"] == "c" and mc["parallel"] == "openmp"
    assert mc["robust"] is False
    assert mc["fraction_within_1m"] < 1.0 and mc["h_error_abs_max"] > 1.0
    assert mc["diverged"] == 0


def _mc_factors(runs, seed=2):
    """2f's perturbation factors as the exam states them: independent uniform draws in 1 ± 20 %
    of numpy's default_rng(2), one row per run, one column per perturbed parameter."""
    return 1 + np.random.default_rng(seed).uniform(-0.2, 0.2, size=(runs, 5))


def _independent_run(factors):
    """h(T) - h_d of one 2f run by scipy's DOP853 on the closed loop's right-hand side, the
    controller's m, C_L0, C_Lalpha, C_Ldelta_e, C_Dp scaled by ``factors``, the plant nominal."""
    from scipy.integrate import solve_ivp

    cl = P2.closed_loop()
    loop = cl["model"]
    nominal = P2.run_altitude_step(steps=1)
    tr = nominal["trim"]
    values = {"k1": 0.5, "k2": 2.0, "h_d": 150.0, "V_ref": 35.0, "delta_t0": tr.delta_t,
              **{n: P2.LOOP[n] for n in ("hdot_max", "k_ref", "kV_p", "kV_i", "k_phi", "k_p",
                                         "k_r", "delta_e_max")}}
    for name, fac in zip(("m", "C_L0", "C_Lalpha", "C_Ldelta_e", "C_Dp"), factors):
        values[f"{name}_ctrl"] = loop.var(name).default * fac
    P = loop.param_values(values)
    x0 = nominal["result"].x[0]
    assert x0[loop.state_names.index("h")] == 100.0
    rhs = cl["rhs"]
    sol = solve_ivp(lambda t, x: np.array(rhs(x, P)).ravel(), (0.0, 30.0), x0, method="DOP853",
                    rtol=1e-10, atol=1e-10)
    return sol.y[loop.state_names.index("h"), -1] - 150.0


def test_2f_monte_carlo_is_seeded_and_its_runs_equal_independent_integrations():
    """The draws are default_rng(2)'s (dropping or changing the seed fails), each run's altitude
    error at T = 30 s equals scipy's integration of that run, and the statistics are those of
    the independently integrated errors."""
    M = 5
    mc = P2.monte_carlo_robustness(runs=M)
    f = _mc_factors(M)
    np.testing.assert_array_equal(mc["factors"], f)
    assert mc["T"] == 30.0 and mc["perturbed"] == ["m", "C_L0", "C_Lalpha", "C_Ldelta_e", "C_Dp"]
    err = np.array([_independent_run(row) for row in f])
    np.testing.assert_allclose(mc["errors"], err, rtol=0, atol=1e-5)
    assert mc["h_error_mean"] == pytest.approx(err.mean(), abs=1e-5)
    assert mc["h_error_std"] == pytest.approx(err.std(), abs=1e-5)
    assert mc["h_error_abs_max"] == pytest.approx(np.abs(err).max(), abs=1e-5)
    assert mc["fraction_within_1m"] == np.mean(np.abs(err) <= 1.0)
    worst = int(np.argmax(np.abs(err)))
    assert mc["worst_factors"] == pytest.approx(dict(zip(mc["perturbed"], f[worst])), rel=1e-15)
    # another seed draws other factors (the seed is honoured, not ignored)
    np.testing.assert_array_equal(P2.monte_carlo_robustness(runs=2, seed=5)["factors"],
                                  _mc_factors(2, seed=5))


def test_2f_thousand_runs_are_the_seeded_draws_and_the_worst_is_integrated_independently(res):
    mc, data = res["2f"], res.data["mc"]
    np.testing.assert_array_equal(data["factors"], _mc_factors(mc["runs"]))
    worst = np.array([mc["worst_factors"][n] for n in mc["perturbed"]])
    # the worst run is the most violent one: RK4 at 0.02 s and DOP853 agree to about 5e-5 m
    assert abs(_independent_run(worst)) == pytest.approx(mc["h_error_abs_max"], abs=5e-4)


@pytest.mark.parametrize("params", [None, {"Va": 25.0, "k1": 0.3, "k2": 1.5, "h_d": 130.0}])
def test_closed_loop_settles(params):
    s = P2.run_altitude_step(params)["summary"]
    assert s["backend"] == "c"
    assert abs(s["h_error_final"]) < 1.0
    assert s["Va_error_max_last_10s"] < 1.0
    assert not s["elevator_saturated"]


@pytest.mark.parametrize("hd", [300.0, 60.0])
def test_large_climb_and_descent_settle(hd):
    """A 200 m climb (80 s at 2.5 m/s) and a 40 m descent end within the requirement: |h - h_d|
    <= 1 m and |V_a - V_ref| <= 1 m/s (issue 4), the run being long enough to get there."""
    sim = P2.run_altitude_step({"h_d": hd})
    s = sim["summary"]
    assert abs(s["h_error_final"]) <= 1.0
    assert abs(s["Va_error_final"]) <= 1.0 and s["Va_error_max_last_10s"] <= 1.0
    assert s["settling_time_1m"] < sim["result"].t[-1]
    assert not s["elevator_saturated"]


def test_horizons_cover_the_climb_and_keep_the_exam_defaults():
    # the exam's 50 m step keeps its horizons: 60 s nominal, 30 s Monte Carlo
    assert P2.run_altitude_step()["summary"]["steps"] * P2.LOOP["dt"] == pytest.approx(60.0)
    assert P2.monte_carlo_robustness(runs=2)["T"] == 30.0
    # 200 m at 2.5 m/s is an 80 s climb; both runs outlast it
    assert P2.run_altitude_step({"h_d": 300.0})["result"].t[-1] > 80.0
    assert P2.monte_carlo_robustness({"h_d": 300.0}, runs=2)["T"] > 80.0


@pytest.mark.parametrize("bad,exc", [({"k1": 0}, ParameterError), ({"k1": -1}, ParameterError),
                                     ({"k2": 0}, ParameterError), ({"Va": 0}, ParameterError),
                                     ({"Va": -10}, ParameterError), ({"Va": 4.0}, DesignError),
                                     ({"zeta": 1}, ParameterError)])
def test_bad_input(bad, exc):
    with pytest.raises(exc) as e:
        P2.solve(bad)
    assert "\n" not in str(e.value)


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="needs make and cc")
def test_codegen_standalone(tmp_path):
    from gnc_sym.models.uav import trim

    out = tmp_path / "law"
    files = P2.export_law(out)
    assert len(files) == 4
    subprocess.run(["make", "-C", str(out)], check=True, capture_output=True)
    T = trim(35.0)
    x = T.x.copy()
    x[2] = 120.0
    args = [repr(float(v)) for v in x] + ["150.0"]
    got = float(subprocess.run([str(out / "example"), *args], check=True, capture_output=True,
                               text=True).stdout.split()[0])
    cl = P2.closed_loop()
    ref = float(cl["law"](x, 150.0, P2._model().param_values(), 0.5, 2.0))
    assert got == pytest.approx(ref, rel=1e-12)
    # at the trim with h = h_d the law returns the trim elevator, up to the small-angle error
    # of the reduced model (z2 = u theta - w = u (theta - tan theta) != 0 at the exact trim)
    x[2] = 150.0
    assert float(cl["law"](x, 150.0, P2._model().param_values(), 0.5, 2.0)) == pytest.approx(
        T.delta_e, abs=1e-6)
    with pytest.raises(Exception, match="not empty"):
        P2.export_law(out)


def test_codegen_example_states_the_sample_rate(res, tmp_path):
    """example.c opens with the sampling requirement of the 2d ZOH analysis (issue: the law is
    continuous-time; sampled at 5 ms or 10 ms it destabilises the pitch mode)."""
    P2.export_law(tmp_path / "law")
    src = (tmp_path / "law" / "example.c").read_text()
    head = src[:src.index("#include")]
    rho = res["2d"]["sampled_spectral_radius"]
    for ts, r in rho.items():          # keys: Ts in seconds
        assert f"Ts = {float(ts) * 1e3:>3g} ms: spectral radius {r:.4f}" in head
    # the requirement: the slowest checked rate whose sampled loop is stable (radius < 1)
    stable = [float(ts) for ts, r in rho.items() if r < 1.0]
    assert stable == [0.002]
    assert "REQUIRED: call delta_e at Ts <= 2 ms" in head
    assert "k1 = 0.5 1/s, k2 = 2 1/s" in head
    assert "Ts <= 2 ms" in " ".join(res["2d"]["not_covered"])


@pytest.fixture(scope="module")
def report_run(res, tmp_path_factory):
    """``P2r.report`` run once for the two report tests, as each ran it before: with the step
    run and the Monte Carlo refused (the report draws from Result.data) and every figure saved
    recorded. Returns (markdown, saved, folder)."""
    from report_figures import report_once

    folder = tmp_path_factory.mktemp("p2_report")
    md, saved = report_once(P2r, res, folder, message="report() simulated again",
                            refuse=[(P2, "run_altitude_step"), (P2, "monte_carlo_robustness")])
    return md, saved, folder


def test_report_draws_from_result_data(res, report_run):
    """report() uses the runs solve() made (Result.data), and renders alpha1_dot as a dot."""
    assert not hasattr(P2, "_MC_CACHE")
    assert len(res.data["mc"]["errors"]) == res["2f"]["runs"] >= 1000
    md, _, folder = report_run          # made with the runs refused
    for png in ("p2_altitude_step.png", "p2_montecarlo.png"):
        assert (folder / png).stat().st_size > 1000
    assert r"\dot\alpha_1" in md and "1 dot" not in md
    j = to_jsonable(res)
    assert "errors" not in j["2f"] and "factors" not in j["2f"]


def test_2f_nominal_loop_settles_where_the_perturbed_ones_do_not(res):
    nom = res["2f"]["nominal_step"]
    assert abs(nom["h_error_final"]) < 1.0 and abs(nom["Va_error_final"]) < 1.0
    assert res["2f"]["fraction_within_1m"] < 1.0


def test_report_figures_explain_themselves(res, report_run):
    """Legends for every line (the ±1 m tolerance too), alt texts; δ_e and δ_t on their own axes."""
    from report_figures import check_report_figures, unexplained_artists

    md, saved, _ = report_run
    check_report_figures(P2r, res, None, None, ran=(md, saved))
    figs = dict((name, fig) for fig, name in saved)
    step = figs["p2_altitude_step.png"]
    units = [ax.get_ylabel() for ax in step.axes]
    de = [u for u in units if "delta_e" in u]
    dt = [u for u in units if "delta_t" in u]
    assert de == [r"$\delta_e$ (deg)"] and dt == [r"$\delta_t$ (%)"], units
    mc = figs["p2_montecarlo.png"]
    labels = [t.get_text() for t in mc.axes[0].get_legend().get_texts()]
    assert "±1 m tolerance" in labels
    # the check itself: an unlabelled line is caught
    from matplotlib.figure import Figure
    f = Figure()
    ax = f.subplots()
    ax.plot([0, 1], [0, 1], label="a")
    ax.axhline(0.5)
    ax.legend()
    assert [b[2] for b in unexplained_artists(f)] == ["_child1"]


def test_montecarlo_bench_flies_every_repetition(tmp_path, monkeypatch):
    """`bench --scenario uav-montecarlo`: each of the REPS serial and REPS OpenMP wall times is a
    flight of all the runs measured there, even with the result cache on (the bench once read
    the cached entry's wall time, the same number REPS times: min == max == every entry).
    The result entries go to tmp_path; the compiled libraries are the suite's."""
    from gnc_sym import resultcache

    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", "on")
    monkeypatch.setattr(resultcache, "entry_path", lambda kind, key: tmp_path / f"{kind}_{key}")
    monkeypatch.setattr(P2, "_numba_peer", lambda N: None)
    monkeypatch.setattr(P2._AltitudeScenario, "bench", lambda self, steps: {   # not timed here
        "final_state": {}, "ns_per_step": {"numpy_loop": 1.0}})
    flights = []
    real = P2.monte_carlo

    def counting(step, x0, N, P, openmp=True, **kw):
        res = real(step, x0, N, P, openmp=openmp, **kw)
        flights.append((openmp, res.final_dict()["h"].size, N))
        return res

    monkeypatch.setattr(P2, "monte_carlo", counting)
    sc = P2.SCENARIOS["uav-montecarlo"]
    b = sc.bench(steps=20)
    M = b["runs"]
    assert b["steps"] == 20 and b["repetitions"] == sc.REPS == 5 and M == P2.MC["runs"]
    for par in (False, True):
        assert flights.count((par, M, 20)) >= sc.REPS   # (+1: the statistics, if not cached)
    wall = b["wall_time_s"]
    for mode in ("serial", "openmp"):
        times = wall[f"{mode}_all"]
        assert len(times) == sc.REPS and len(set(times)) == sc.REPS
        assert wall[f"{mode}_min_max"] == [min(times), max(times)]
        assert wall[mode] == float(np.median(times))
