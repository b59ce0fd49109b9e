"""Problem 3 end to end: solve() keys, 3f checks, the 10^6-step covariance run, bad input."""
import json

import numpy as np
import pytest

from gnc_sym.derivations import problem3 as p3
from gnc_sym.derivations import problem3_report as p3r
from gnc_sym.errors import ParameterError
from gnc_sym.io import to_jsonable

from test_navigation import R_np, S_np, exam_forms


@pytest.fixture(scope="module")
def result():
    return p3.solve()


def test_contract_keys(result):
    for k in ("3a", "3b", "3c", "3d", "3e", "3f", "params"):
        assert k in result
    for k in ("x", "u", "M", "D", "A_t", "B", "C_t", "D_t", "E"):
        assert k in result["3c"] and k in result["3d"]
    assert "observable" in result["3d"]
    for k in ("K1", "K2", "error_poles", "P"):
        assert k in result["3e"]
    for k in ("phi", "theta", "psi", "p", "q", "r"):
        assert k in result["params"]
    json.dumps(to_jsonable(result))   # serialisable as the CLI needs


def test_3b_identity_holds(result):
    assert result["3b"]["max_identity_error"] < 1e-12


def test_3b_identity_check_sees_a_wrong_specific_force(monkeypatch):
    """identity_32 is a check that can fail: with the engine's z2 made wrong on purpose, it
    reports an error of the size of the term made wrong (bounds worked by hand)."""
    import casadi as ca

    orig = p3.nav.specific_force
    # drop the transport term S(ω)vᵇ: the error is max |(ω × vᵇ)_i| over the samples, at most
    # |ω| |vᵇ| = √3 · 3√3 = 9 for ω ∈ (−1, 1)³, vᵇ ∈ (−3, 3)³, and far from 0 over 50 samples
    monkeypatch.setattr(p3.nav, "specific_force",
                        lambda Th, om, v, vd, g: orig(Th, om, v, vd, g) - ca.cross(om, v))
    assert 0.5 < p3.identity_32(n_points=50) <= 9.0
    # flip gravity: the error is 2 |Rᵀ gⁿ|_∞, between 2 · 9.81/√3 and 2 · 9.81
    monkeypatch.setattr(p3.nav, "specific_force",
                        lambda Th, om, v, vd, g: orig(Th, om, v, vd, -g))
    assert 2 * 9.81 / np.sqrt(3) <= p3.identity_32(n_points=50) <= 2 * 9.81 + 1e-9


def test_3b_specific_force_is_eq_32_written_in_numpy():
    """Independent of identity_32: the model's z2 (nav.specific_force) at random states against
    eq. (32), z2 = vdot_b + omega x v_b - R^T g_n, with R from elementary rotations here."""
    import casadi as ca

    Th, om, v, vd, g = (ca.SX.sym(n, 3) for n in ("Theta", "omega", "v", "vdot", "g"))
    z2 = ca.Function("z2", [Th, om, v, vd, g], [p3.nav.specific_force(Th, om, v, vd, g)])
    rng = np.random.default_rng(11)
    g_n = np.array([0.0, 0.0, 9.81])
    for _ in range(100):
        phi, psi = rng.uniform(-np.pi, np.pi, 2)
        theta = rng.uniform(-1.4, 1.4)
        omega, vb, vbd = rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3)
        claim = vbd + np.cross(omega, vb) - R_np(phi, theta, psi).T @ g_n
        got = np.array(z2([phi, theta, psi], omega, vb, vbd, g_n)).ravel()
        np.testing.assert_allclose(got, claim, rtol=0, atol=1e-12)


def test_3c_3d_equal_exam_forms_at_the_given_attitude(result):
    P = result["params"]
    R, S = R_np(P["phi"], P["theta"], P["psi"]), S_np([P["p"], P["q"], P["r"]])
    for key, bias in (("3c", False), ("3d", True)):
        A, B, C, Dm, E = exam_forms(R, S, np.asarray(P["M"]), np.asarray(P["D"]), bias)
        got = result[key]
        for name, ref in (("A_t", A), ("B", B), ("C_t", C), ("D_t", Dm), ("E", E)):
            np.testing.assert_allclose(got[name], ref, atol=1e-12, err_msg=f"{key} {name}")
    assert result["3d"]["observable"] is True


def test_3c_at_random_attitudes_and_rates():
    rng = np.random.default_rng(8)
    mods = p3.models()
    M, D = p3.nav.remus100_MD(p3.U0)
    for _ in range(10):
        th = rng.uniform(-1.4, 1.4, 3)
        w = rng.uniform(-0.5, 0.5, 3)
        got = p3._ltv_answer(mods["ltv"], np.concatenate([th, w]))
        A, B, C, Dm, E = exam_forms(R_np(*th), S_np(w), M, D, False)
        np.testing.assert_allclose(got["A_t"], A, atol=1e-12)
        np.testing.assert_allclose(got["C_t"], C, atol=1e-12)
        np.testing.assert_allclose(got["D_t"], Dm, atol=1e-12)


def test_3e_ins_observer_is_ges_for_every_R(result):
    e = result["3e"]
    K1, K2 = np.asarray(e["K1"]), np.asarray(e["K2"])
    Ae = np.block([[-K1, np.eye(3)], [-K2, np.zeros((3, 3))]])   # the (45)-(46) error dynamics
    np.testing.assert_allclose(e["A_e"], Ae, atol=1e-12)
    assert e["error_dynamics_depend_on_R"] is False
    assert np.all(np.real(e["error_poles"]) < 0)
    P, lam = np.asarray(e["P"]), e["decay_rate"]
    assert lam > 0 and np.linalg.eigvalsh(P).min() > 0
    assert np.linalg.eigvalsh(Ae.T @ P + P @ Ae + 2 * lam * P).max() <= 1e-9
    assert e["ua_identity_error"] < 1e-12
    assert e["sampled_spectral_radius"] < 1


def test_3f_bias_converges_and_nees_is_consistent(result):
    f = result["3f"]
    assert np.abs(f["bias_error"]["final"]).max() < 1e-2
    assert f["bias_error"]["max_last_50s"] < 1e-2
    lo, hi = f["nees"]["bounds_95"]
    assert lo < f["nees"]["average"] < hi
    # the model-based KF dead-reckons through the outage much better than the plain INS
    assert f["max_position_error_outage"]["kf"] < f["max_position_error_outage"]["ins"]
    # the cost is reported (a number per estimator); timings are not compared in tests
    assert set(f["ns_per_step"]) >= {"kf", "ins"}


def test_covariance_stays_spd_over_a_million_steps():
    r = p3.covariance_long_run(10 ** 6)
    assert r["steps"] == 10 ** 6
    assert r["min_pivot"] > 0          # every LDL pivot of every P_k is positive: P_k > 0
    assert np.isfinite(r["max_variance"]) and r["max_variance"] < 10
    # the final P itself, checked here with scipy (P is symmetrised by construction, so its
    # symmetry proves nothing; its factorisation does): positive definite, and the fold's running
    # extremes bracket what scipy finds at the last step
    import scipy.linalg as sla

    Pf = np.asarray(r["P_final"])
    assert Pf.shape == (9, 9) and np.all(np.isfinite(Pf))
    _lu, dd, _perm = sla.ldl(Pf, lower=True)
    assert np.all(np.diag(dd) > 0) and np.allclose(dd, np.diag(np.diag(dd)))
    sla.cholesky(Pf)                   # raises LinAlgError unless P_final > 0
    assert r["min_pivot"] <= np.diag(dd).min() * (1 + 1e-9)
    assert r["max_variance"] >= np.diag(Pf).max()


@pytest.fixture(scope="module")
def report_run(result, tmp_path_factory):
    """``p3r.report`` run once for the three report tests below, as each ran it before: with
    ``p3.run_estimators`` refused (the report draws from result.data, it does not run the
    estimators again) and every figure it saves recorded. Returns (markdown, saved, folder)."""
    from report_figures import report_once

    folder = tmp_path_factory.mktemp("p3_report")
    md, saved = report_once(p3r, result, folder, refuse=[(p3, "run_estimators")],
                            message="report() ran the estimators again")
    return md, saved, folder


def test_report_and_text(result, report_run):
    md, _, folder = report_run
    assert "3f" in md and (folder / "p3_errors.png").exists()
    assert (folder / "p3_bias_nees.png").exists()
    assert "Problem 3" in p3r.text(result)


@pytest.mark.parametrize("params, name", [
    ({"M": np.diag([1.0, 1.0, 0.0])}, "M"),
    ({"M": np.eye(2)}, "M"),
    ({"D": np.ones((3, 4))}, "D"),
    ({"var_gnss": -1.0}, "var_gnss"),
    ({"var_acc": -4e-4}, "var_acc"),
    ({"theta": np.pi / 2}, "theta"),
    ({"speed": 1.0}, "speed"),
])
def test_bad_input_is_a_parameter_error(params, name):
    with pytest.raises(ParameterError) as e:
        p3.solve(params)
    assert e.value.name == name



def test_report_draws_from_result_data(result, report_run):
    _, _, folder = report_run           # made with run_estimators refused
    assert (folder / "p3_errors.png").stat().st_size > 1000
    assert "run" in result.data and "run" not in to_jsonable(result)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # 10 s: no samples after the 30 s transient
def test_runs_equal_one_plain_run_of_the_step():
    """run_estimators runs run 0 through simulate and the NEES of every run through the engine's
    Monte Carlo (generated C, per-step inputs): run 0 must equal one plain VM run of the same step
    over the same noise, drawn independently here, and a second run must not leak into the
    first."""
    P, M, D = p3.resolve(None)
    mods = p3.models(M, D)
    N = 1009
    outage = (2.0, 5.0)
    got = p3.run_estimators(P, M, D, duration=N * p3.H_IMU, outage=outage, runs=2, mods=mods)
    one = p3.run_estimators(P, M, D, duration=N * p3.H_IMU, outage=outage, runs=1, mods=mods)
    np.testing.assert_array_equal(got["kf_x"], one["kf_x"])
    # the reference: the same draws as run_estimators (noise, then the initial error), one call
    from gnc_sym.simulate import simulate

    kf, obs, _ins = p3._filters(P, mods)
    step = p3._combined_step(mods, kf, obs, p3.nav.manoeuvre(D, p3.U0))
    rng = np.random.default_rng(0)
    t = np.arange(N) * p3.H_IMU
    gnss = (np.arange(N) % 100 == 0) & ~((t >= outage[0]) & (t < outage[1]))
    W = np.hstack([rng.normal(scale=np.sqrt(P["q_v"] / p3.H_IMU), size=(N, 3)),
                   rng.normal(scale=np.sqrt(P["var_gnss"]), size=(N, 3)),
                   rng.normal(scale=np.sqrt(P["var_acc"]), size=(N, 3)), gnss[:, None]])
    x0 = np.concatenate([np.zeros(3), [p3.U0, 0, 0], p3.BIAS_TRUE])
    xh = x0 + np.linalg.cholesky(p3._P0()) @ rng.normal(size=9)
    xh[6:] = 0.0
    R0 = p3.Rzyx(0.0, 0.0, 0.3)
    s0 = np.concatenate([[0.0], x0, xh, p3._P0().ravel(order="F"), xh[0:3], R0 @ xh[3:6]])
    ref = simulate(step, s0, N, inputs=W, backend="vm")
    np.testing.assert_allclose(one["kf_x"], ref.outputs["kf_x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(one["ins_x"], ref.outputs["ins_x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(one["nees_mc"], ref.outputs["nees"], rtol=1e-10, atol=0)


def test_report_figures_explain_themselves(result, report_run):
    """p3_bias_nees names its outage band, 95 % NEES bounds and true biases; distinct alt texts."""
    from report_figures import check_report_figures

    md, saved, _ = report_run
    check_report_figures(p3r, result, None, None, ran=(md, saved))
    fig = dict((name, fig) for fig, name in saved)["p3_bias_nees.png"]
    labels = " | ".join(t.get_text() for ax in fig.axes if ax.get_legend()
                        for t in ax.get_legend().get_texts())
    for part in ("GNSS outage", "95 % lower bound", "95 % upper bound", "true $b_x$", "NEES"):
        assert part in labels, (part, labels)
    assert "![errors]" not in md


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_nonfinite_nees_run_is_reported_from_the_runs_without_flying_run_0_again(monkeypatch):
    """A run whose NEES turned NaN is one SimulationError naming its step, its time and the run,
    from run 0's outputs as the runs returned them: simulate is not called after the runs."""
    from gnc_sym.errors import SimulationError

    P, M, D = p3.resolve(None)
    mods = p3.models(M, D)
    runs, flights = p3._estimator_runs, []

    def nan_in_run_1(*a, **k):
        out = dict(runs(*a, **k))
        nees = np.array(out["nees_runs"], dtype=float)
        nees[1, 37:] = np.nan      # run 1 from step 37 (t = 0.37 s at 100 Hz)
        out["nees_runs"] = nees
        monkeypatch.setattr(p3, "simulate", lambda *a, **k: flights.append(a) or 1 / 0)
        return out

    monkeypatch.setattr(p3, "_estimator_runs", nan_in_run_1)
    with pytest.raises(SimulationError) as err:
        p3.run_estimators(P, M, D, duration=100 * p3.H_IMU, outage=(0.2, 0.5), runs=2, mods=mods)
    assert "step 37 (t = 0.37 s)" in str(err.value) and "run(s) 1 of 2" in str(err.value)
    assert flights == []
