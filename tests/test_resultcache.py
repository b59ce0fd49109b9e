"""The verified across-run result cache (gnc_sym.resultcache): what is loaded is checked first.

Each test turns the cache on for itself, in a private folder (the suite runs with it off,
tests/conftest.py). Independent values: the LOS cross-track dynamics of 1e worked by hand,
f(y_e) = -U Kp y_e / sqrt(1 + Kp^2 y_e^2) (Fossen 2021, Ch. 12), and a Lyapunov certificate
checked by its eigenvalues.
"""
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import pytest
import sympy as sp

from gnc_sym import codegen, resultcache as rc

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@pytest.fixture
def on(result_cache_on):
    """The result cache on, in a fresh folder (tests/conftest.py)."""
    return result_cache_on


def _entries(folder, kind):
    return sorted((folder / "results").glob(f"{kind}_*.json"))


def _rewrite(path, mutate):
    """Replace an entry's payload by ``mutate(decoded value)`` with a VALID digest: only the
    numeric check can tell."""
    head, payload = path.read_text().split("\n", 1)
    meta = json.loads(head)
    data = path.with_suffix(".bin")
    blob = data.read_bytes() if "blob_sha256" in meta else b""
    blobs = []
    new = json.dumps(rc.encode(mutate(rc.decode(json.loads(payload), blob)), blobs),
                     separators=(",", ":"))
    meta["sha256"] = hashlib.sha256(new.encode()).hexdigest()
    meta.pop("blob_sha256", None)
    if blobs:          # large arrays: their data file rewritten, with its valid digest
        data.write_bytes(b"".join(blobs))
        meta["blob_sha256"] = hashlib.sha256(b"".join(blobs)).hexdigest()
    path.write_text(json.dumps(meta) + "\n" + new)


def test_encoding_gives_back_the_same_value():
    x, u = sp.Symbol("x", positive=True), sp.Dummy("u")
    value = {"e": x ** 2 + sp.sqrt(2) * u, x: [1, -0.0, math.nan, math.inf, (3, "z")],
             "M": sp.Matrix([[x, 1], [0, sp.Rational(1, 3)]]), "a": np.arange(6.0).reshape(2, 3),
             "g": np.float64(0.1), "b": np.array([True, False]), "c": 1 + 2j}
    back = rc.decode(json.loads(json.dumps(rc.encode(value))))
    assert rc._same(back, value)
    assert back["e"].free_symbols == {x, u} and back["e"].subs({x: 2, u: 1}) == 4 + sp.sqrt(2)
    assert math.copysign(1.0, back[x][1]) == -1.0 and math.isnan(back[x][2])
    assert back["a"].dtype == np.float64 and back["a"][1, 2] == 5.0
    with pytest.raises(TypeError):
        rc.encode(object())


def test_second_call_is_loaded_and_checked_not_computed(on):
    calls, checks = [], []

    def compute():
        calls.append(1)
        return {"y": np.linspace(0.0, 1.0, 5)}

    def check(v):
        checks.append(v)
        return True

    first = rc.cached("test.lin", {"n": 5}, compute, check)
    assert len(calls) == 1 and len(checks) == 1     # checked before it is stored
    rc.reset_stats()                     # a new process: nothing in memory, the file remains
    second = rc.cached("test.lin", {"n": 5}, compute, check)
    assert len(calls) == 1 and len(checks) == 2     # loaded, and checked again before use
    assert second["y"].tobytes() == first["y"].tobytes()
    assert rc.stats().hits == 1 and rc.stats().computed == 0
    rc.cached("test.lin", {"n": 6}, compute, check)          # other inputs: another key
    assert len(calls) == 2 and len(_entries(on, "test.lin")) == 2


def test_off_neither_reads_nor_writes(on, monkeypatch):
    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", "off")
    calls = []
    for _ in range(2):
        rc.cached("test.off", None, lambda: calls.append(1) or 1.0)
    assert len(calls) == 2 and not (on / "results").exists()


def test_an_unusable_cache_folder_costs_the_cache_not_the_answer(on, tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("GNC_SYM_CACHE", str(blocker / "cache"))   # cannot be created
    calls = []
    for _ in range(2):
        assert rc.cached("test.ro", None, lambda: calls.append(1) or 2.5) == 2.5
    assert len(calls) == 2 and rc.stats().not_stored == 2


def test_a_damaged_entry_is_recomputed(on):
    calls = []
    rc.cached("test.dmg", None, lambda: calls.append(1) or [1.5, 2.5])
    (path,) = _entries(on, "test.dmg")
    text = path.read_text()
    path.write_text(text.replace("2.5", "2.4"))       # a flipped digit: the digest no longer fits
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="SHA-256"):
        assert rc.cached("test.dmg", None, lambda: calls.append(1) or [1.5, 2.5]) == [1.5, 2.5]
    assert len(calls) == 2 and rc.stats().rejected == 1
    path.write_text("{not json")                       # truncated / garbage
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="unreadable"):
        rc.cached("test.dmg", None, lambda: calls.append(1) or [1.5, 2.5])
    assert len(calls) == 3
    rc.reset_stats()                                   # and it was rewritten whole
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc.cached("test.dmg", None, lambda: calls.append(1) or [1.5, 2.5])
    assert len(calls) == 3


def test_a_wrong_expression_with_a_valid_digest_fails_the_model_check(on):
    """1e's LOS dynamics: an entry whose f is wrong (sign flipped) but whose digest fits is
    caught by the spot check against the composed CasADi model and recomputed."""
    from gnc_sym.derivations import problem1 as p1

    p1.los_cross_track()
    (path,) = _entries(on, "problem1.los_cross_track")

    def flip(v):
        return {**v, "f": -v["f"]}

    _rewrite(path, flip)
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
        e = p1.los_cross_track()
    assert rc.stats().rejected == 1 and rc.stats().computed == 1
    y, U, Kp = sp.symbols("y_e U Kp")
    # by hand: U = 2, Kp = 0.5, y_e = 3: -2*0.5*3/sqrt(1 + 2.25) = -3/sqrt(3.25)
    assert float(e["f"].subs({y: 3, U: 2, Kp: 0.5})) == pytest.approx(-3 / math.sqrt(3.25), 1e-14)
    rc.reset_stats()                                   # the rewritten entry is sound again
    assert p1.los_cross_track()["f"] == e["f"] and rc.stats().hits == 1


def test_a_wrong_certificate_is_rejected_by_its_inequality(on):
    from gnc_sym.lyapunov import lyapunov_certificate

    A = np.array([[-1.0, 10.0], [0.0, -1.0]])
    lyapunov_certificate(A, rate=0.1)
    (path,) = _entries(on, "lyapunov.certificate")
    # P = I does not certify A: A^T + A has the eigenvalue 8 > 0 (by hand)
    _rewrite(path, lambda v: (np.eye(2), v[1], v[2]))
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning):
        c = lyapunov_certificate(A, rate=0.1)
    assert np.linalg.eigvalsh(c.P).min() > 0
    assert np.linalg.eigvalsh(A.T @ c.P + c.P @ A + 0.2 * c.P).max() <= 1e-7 * np.abs(c.P).max()


@needs_cc
def test_monte_carlo_entry_is_checked_by_flying_runs_again(on):
    from gnc_sym.derivations import problem2 as p2

    first = p2.monte_carlo_robustness(runs=8)
    (path,) = _entries(on, "problem2.monte_carlo")

    def nudge(v):
        fin = dict(v["final"])
        fin["h"] = fin["h"] + 1e-9                     # every run off by a nanometre
        return {**v, "final": fin}

    _rewrite(path, nudge)
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
        again = p2.monte_carlo_robustness(runs=8)
    assert again["errors"].tobytes() == first["errors"].tobytes()
    rc.reset_stats()
    hit = p2.monte_carlo_robustness(runs=8)            # sound: loaded, and the same bits
    assert rc.stats().hits == 1 and hit["errors"].tobytes() == first["errors"].tobytes()


@needs_cc
def test_estimator_runs_entry_is_checked_by_flying_runs_again(on):
    """3f's runs (20 s, 3 runs): a NEES sequence off by 1e-12 in one run, or run 0's trajectory
    off in one sample, is caught by the runs flown again (whichever run is drawn: all are off)."""
    from gnc_sym.derivations import problem3 as p3

    P, M, D = p3.resolve()
    kw = dict(duration=20.0, outage=(8.0, 12.0), runs=3)
    first = p3.run_estimators(P, M, D, **kw)
    (path,) = _entries(on, "problem3.estimator_runs")

    def nudge(v):
        run0 = dict(v["run0"])
        run0["kf_x"] = run0["kf_x"].copy()
        run0["kf_x"][5, 0] += 1e-9                     # one sample, early: inside the replay
        return {**v, "run0": run0, "nees_runs": v["nees_runs"] * (1 + 1e-12)}

    _rewrite(path, nudge)
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
        again = p3.run_estimators(P, M, D, **kw)
    assert again["kf_x"].tobytes() == first["kf_x"].tobytes()
    assert again["nees_mc"].tobytes() == first["nees_mc"].tobytes()
    rc.reset_stats()
    hit = p3.run_estimators(P, M, D, **kw)
    assert rc.stats().hits >= 1 and hit["nees_mc"].tobytes() == first["nees_mc"].tobytes()


def test_an_edited_source_gives_a_new_key(on, tmp_path, monkeypatch):
    names = [n for n, _ in rc._source_files()]
    assert "gnc_sym/resultcache.py" in names
    assert "gnc_sym.derivations/problem1.py" in names and "gnc_sym.models/ship.py" in names
    src = tmp_path / "mod.py"
    src.write_text("X = 1\n")
    monkeypatch.setattr(rc, "_source_files", lambda: [("gnc_sym/mod.py", src)])
    rc.reset_stats()
    k1 = rc.entry_key("test.src", {"a": 1.0})
    assert rc.entry_key("test.src", {"a": 1.0}) == k1
    src.write_text("X = 2\n")                          # one edit
    rc.reset_stats()                                   # (a new process reads the source again)
    assert rc.entry_key("test.src", {"a": 1.0}) != k1
    calls = []
    rc.cached("test.src", None, lambda: calls.append(1) or 1.0)
    src.write_text("X = 3\n")
    rc.reset_stats()
    rc.cached("test.src", None, lambda: calls.append(1) or 1.0)
    assert len(calls) == 2                             # the old entry is never looked up


def test_entries_live_in_the_compiled_code_cache_folder_even_without_home(monkeypatch, tmp_path):
    for var in ("GNC_SYM_CACHE", "XDG_CACHE_HOME", "HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr("pathlib.Path.home", lambda: (_ for _ in ()).throw(RuntimeError()))
    p = rc.entry_path("problem1.x", "ab" * 32)
    assert p.parent == codegen.cache_dir() / "results"
    assert str(p).startswith(str(tmp_path)) and p.name == "problem1.x_" + "ab" * 12 + ".json"


#: Fields of ``solve --json`` that are measured times (they differ between any two runs).
_TIMED = [("2f", "wall_time_s"), ("3f", "ns_per_step", "kf"), ("3f", "ns_per_step", "ins"),
          ("3f", "comparison", "kf_disadvantages", 1), ("3f", "comparison", "observer_advantages", 1)]


def _masked(text):
    d = json.loads(text)
    for path in _TIMED:
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = "<timed>"
    return json.dumps(d, indent=1)


@needs_cc
@pytest.mark.slow
def test_cached_and_uncached_solve_json_are_the_same(tmp_path):
    """``solve --problem all --json`` uncached, then filling the cache, then from it: the same
    text but for the measured times; the warm run loads its results (and says so)."""
    env = dict(os.environ, GNC_SYM_CACHE=str(tmp_path / "cache"), MPLBACKEND="Agg",
               MODULES=str(tmp_path / "modules.json"))
    probe = ("import json, os, sys; from gnc_sym.cli import main; status = main(); "
             "open(os.environ['MODULES'], 'w').write(json.dumps(sorted(sys.modules))); "
             "sys.exit(status)")
    cmd = [sys.executable, "-c", probe, "solve", "--problem", "all", "--json", "--quiet",
           "--profile"]

    def run(mode):
        proc = subprocess.run(cmd, env={**env, "GNC_SYM_RESULT_CACHE": mode}, cwd=tmp_path,
                              capture_output=True, text=True, timeout=1200)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stdout, proc.stderr, set(json.loads((tmp_path / "modules.json").read_text()))

    plain, _, mods_plain = run("off")
    filled, err_fill, _ = run("on")
    warm, err_warm, mods_warm = run("on")
    assert "0 from the cache" in err_fill and " 0 computed, 0 rejected" in err_warm
    assert _masked(filled) == _masked(plain)
    assert _masked(warm) == _masked(plain)
    # and only the timed fields differ: the rest is byte for byte what the command printed
    assert warm.count("\n") == plain.count("\n")
    # the warm run solves no LMI (cvxpy, Clarabel), calls no simplify (sympy.physics, loaded by
    # it) and no root finder (scipy.optimize); the uncached one needed all three
    for heavy in ("cvxpy", "clarabel", "sympy.physics", "scipy.optimize"):
        assert heavy in mods_plain and heavy not in mods_warm, heavy
    # nor any of scipy (its Riccati, expm and chi-square results are checked with numpy), nor
    # the numpy submodules that `from numpy import *` (scipy's, lambdify's "numpy") loads
    # (numpy.ma is not among them: np.unique loads it)
    assert "scipy.linalg" in mods_plain and "scipy.special" in mods_plain
    for heavy in ("scipy", "numpy.testing", "numpy.f2py"):
        loaded = sorted(m for m in mods_warm if m == heavy or m.startswith(heavy + "."))
        assert not loaded, loaded[:5]


# -- the numpy-only checks that keep scipy out of a warm solve -----------------------------------

def test_a_wrong_riccati_solution_is_rejected(on):
    """Double integrator, Q = I, R = 1: S = [[sqrt 3, 1], [1, sqrt 3]] by hand (Anderson & Moore
    1990, §3.3). A stored S off by 1e-9, or the other (not stabilising) solution of the same
    equation, is refused and recomputed."""
    from gnc_sym import design

    A, B, Q, R = [[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), [[1.0]]
    s3 = math.sqrt(3.0)
    K, S, _ = design.lqr(A, B, Q, R, cache=True)
    np.testing.assert_allclose(S, [[s3, 1.0], [1.0, s3]], rtol=1e-12)
    np.testing.assert_allclose(K, [[1.0, s3]], rtol=1e-12)
    (path,) = _entries(on, "design.care")
    other = np.array([[-s3, 1.0], [1.0, -s3]])          # A^T S + S A - S B B^T S + I = 0 too
    assert np.abs(np.array(A).T @ other + other @ np.array(A)
                  - other @ np.array(B) @ np.array(B).T @ other + Q).max() < 1e-12
    for wrong in (lambda v: v * (1 + 1e-9), lambda v: other):
        _rewrite(path, wrong)
        rc.reset_stats()
        with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
            _, S2, _ = design.lqr(A, B, Q, R, cache=True)
        np.testing.assert_allclose(S2, [[s3, 1.0], [1.0, s3]], rtol=1e-12)
        assert rc.stats().rejected == 1
    rc.reset_stats()
    design.lqr(A, B, Q, R, cache=True)
    assert rc.stats().hits == 1


def test_a_wrong_matrix_exponential_is_rejected(on):
    """exp([[0, w], [-w, 0]]) is the rotation [[cos w, sin w], [-sin w, cos w]] (by hand); its
    transpose, or it off by 1e-10, is refused."""
    from gnc_sym import linear

    w = 0.7
    M = np.array([[0.0, w], [-w, 0.0]])
    rot = np.array([[math.cos(w), math.sin(w)], [-math.sin(w), math.cos(w)]])
    np.testing.assert_allclose(linear.expm(M, cache=True), rot, rtol=0, atol=1e-15)
    (path,) = _entries(on, "linear.expm")
    for wrong in (lambda v: v.T.copy(), lambda v: v * (1 + 1e-10)):
        _rewrite(path, wrong)
        rc.reset_stats()
        with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
            E = linear.expm(M, cache=True)
        np.testing.assert_allclose(E, rot, rtol=0, atol=1e-15)
    assert linear.expm_ok(M, rot) and not linear.expm_ok(M, rot.T)


def test_gamma_p_closed_forms():
    """P(1, x) = 1 - exp(-x), P(1/2, x) = erf(sqrt x), P(2, x) = 1 - (1 + x) exp(-x)
    (Abramowitz & Stegun 6.5.13, 6.5.17)."""
    from gnc_sym.estimation import gamma_p

    for x in (1e-3, 0.4, 1.0, 3.0, 12.0):
        assert gamma_p(1, x) == pytest.approx(1 - math.exp(-x), rel=1e-14, abs=1e-16)
        assert gamma_p(0.5, x) == pytest.approx(math.erf(math.sqrt(x)), rel=1e-14, abs=1e-16)
        assert gamma_p(2, x) == pytest.approx(1 - (1 + x) * math.exp(-x), rel=1e-13, abs=1e-16)
    assert gamma_p(3.0, 0.0) == 0.0


def test_a_wrong_chi_square_quantile_is_rejected(on):
    """The 97.5 % quantile of chi-square with 90 degrees of freedom is 118.136 (tables, e.g.
    NIST/SEMATECH e-Handbook 1.3.6.7.4); a stored value off by 1e-11 of itself is refused."""
    from gnc_sym.estimation import chi2_quantile

    x = chi2_quantile(0.975, 90, cache=True)
    assert x == pytest.approx(118.136, abs=5e-4)
    (path,) = _entries(on, "estimation.chi2_quantile")
    _rewrite(path, lambda v: v * (1 + 1e-11))
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
        assert chi2_quantile(0.975, 90, cache=True) == x
    rc.reset_stats()
    assert chi2_quantile(0.975, 90, cache=True) == x and rc.stats().hits == 1


def test_a_wrong_gramian_entry_is_rejected_by_the_segments_flown_again(on):
    """ẋ = [[0, 1], [0, 0]] x, z = x₁: Φ = [[1, t], [0, 1]], W(0, T) = [[T, T²/2], [T²/2, T³/3]]
    by hand (RK4 integrates these polynomials exactly). A stored last state off by 1e-12, or a
    first state that is not the start, is refused; the segmented fold gives the one fold's bits."""
    import casadi as ca

    from gnc_sym import estimation as est

    t = ca.SX.sym("t")
    A = ca.Function("A", [t], [ca.DM([[0.0, 1.0], [0.0, 0.0]]) + 0 * t])
    C = ca.Function("C", [t], [ca.DM([[1.0, 0.0]]) + 0 * t])
    T = 3.0
    want = np.array([[T, T ** 2 / 2], [T ** 2 / 2, T ** 3 / 3]])
    W = est.observability_gramian(A, C, 0.0, T, steps=60, cache=True)
    np.testing.assert_allclose(W, want, rtol=1e-12)
    assert W.tobytes() == est.observability_gramian(A, C, 0.0, T, steps=60).tobytes()
    (path,) = _entries(on, "estimation.observability_gramian")

    def last_off(v):
        v = v.copy()
        v[-1, -1] *= 1 + 1e-12
        return v

    def first_off(v):
        v = v.copy()
        v[0, 0] = 1.0
        return v

    for wrong in (last_off, first_off):
        _rewrite(path, wrong)
        rc.reset_stats()
        with pytest.warns(codegen.CacheRebuildWarning, match="numeric check"):
            again = est.observability_gramian(A, C, 0.0, T, steps=60, cache=True)
        assert again.tobytes() == W.tobytes()
    rc.reset_stats()
    est.observability_gramian(A, C, 0.0, T, steps=60, cache=True)
    assert rc.stats().hits == 1


def test_large_arrays_live_raw_in_a_checked_data_file(on):
    """An array of BLOB_BYTES or more is stored raw beside the entry; a data file with one byte
    changed, or missing, makes the entry recomputed (the digest in the entry's first line)."""
    big = np.arange(rc.BLOB_BYTES // 8 + 3, dtype=float) / 7.0
    calls = []

    def compute():
        calls.append(1)
        return {"big": big, "small": np.arange(3.0), "t": (big[:5].copy(), 1.5)}

    first = rc.cached("test.blob", None, compute)
    (path,) = _entries(on, "test.blob")
    data = path.with_suffix(".bin")
    assert data.stat().st_size == big.nbytes and "blob_sha256" in path.read_text().split("\n")[0]
    rc.reset_stats()
    back = rc.cached("test.blob", None, compute)
    assert len(calls) == 1 and rc._same(back, first) and back["big"].flags.writeable
    raw = bytearray(data.read_bytes())
    raw[100] ^= 1
    data.write_bytes(bytes(raw))
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="data file"):
        assert rc._same(rc.cached("test.blob", None, compute), first)
    data.unlink()
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="data file"):
        rc.cached("test.blob", None, compute)
    assert len(calls) == 3 and data.exists()
