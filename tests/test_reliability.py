"""Reliability: a cached library is loaded only after it is checked; compiles and outputs are all or
nothing on disk; a killed or interrupted run leaves no partial file under a final name.

Independent facts used: the hand value sin(x)*y + atan2(x, y) of the demo function, the ELF magic
number, and the file system itself (what exists after the run)."""
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import casadi as ca
import pytest

from gnc_sym import codegen

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def demo(name):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    return ca.Function(name, [x, y], [ca.sin(x) * y + ca.atan2(x, y)], ["x", "y"], ["r"])


def hand(x, y):
    return math.sin(x) * y + math.atan2(x, y)


def final_files(folder):
    """Files under their final names (no dot-temporaries)."""
    return sorted(p.name for p in Path(folder).iterdir() if not p.name.startswith("."))


@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    """A cache holding the good library of 'rel_demo' and of 'rel_other' (built once)."""
    src = tmp_path_factory.mktemp("seed_cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("GNC_SYM_CACHE", str(src))
    try:
        if codegen.find_compiler() is not None:
            codegen.compile_function(demo("rel_demo"))
            codegen.compile_function(demo("rel_other"))
    finally:
        mp.undo()
    return src


def _copy_seed(seeded, dest):
    dest.mkdir()
    for p in seeded.iterdir():
        if p.is_dir():                   # the pre-key index: copied too, the library decides
            shutil.copytree(p, dest / p.name)
        else:
            shutil.copy2(p, dest / p.name)   # new inodes: nothing this process has mapped
    lib = next(dest.glob("gnc_rel_demo_*.so"))
    other = next(dest.glob("gnc_rel_other_*.so"))
    return lib, other


def _truncate(lib, other):
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 3])


def _flip(lib, other):
    data = bytearray(lib.read_bytes())
    for k in range(64, len(data), 97):
        data[k] ^= 0xFF
    lib.write_bytes(bytes(data))


def _empty(lib, other):
    lib.write_bytes(b"")


def _garbage(lib, other):
    lib.write_bytes(b"this is not a shared library\n" * 100)


def _another_library(lib, other):
    shutil.copy2(other, lib)                                   # the other function's bytes...
    shutil.copy2(other.with_name(other.name + ".sha256"),
                 lib.with_name(lib.name + ".sha256"))          # ...and its genuine digest


def _no_digest(lib, other):
    lib.with_name(lib.name + ".sha256").unlink()


@needs_cc
@pytest.mark.parametrize("damage", [_truncate, _flip, _empty, _garbage, _another_library,
                                    _no_digest], ids=lambda f: f.__name__.strip("_"))
def test_damaged_cache_is_rebuilt_once_with_one_warning(seeded, tmp_path, monkeypatch, damage):
    lib, other = _copy_seed(seeded, tmp_path / "cache")
    damage(lib, other)
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    assert codegen.verify_library(lib, ["rel_demo"]) is not None
    before = codegen.stats().compiles
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = codegen.compile_function(demo("rel_demo"))
    rebuilt = [w for w in caught if issubclass(w.category, codegen.CacheRebuildWarning)]
    assert len(rebuilt) == 1 and len(caught) == 1
    assert "\n" not in str(rebuilt[0].message) and lib.name in str(rebuilt[0].message)
    assert codegen.stats().compiles == before + 1
    assert codegen.last_compile_was_cache_hit() is False
    assert g.is_a("External")
    assert float(g(0.3, -1.2)) == pytest.approx(hand(0.3, -1.2), rel=1e-14)
    assert codegen.verify_library(lib, ["rel_demo"]) is None
    assert lib.read_bytes()[:4] == b"\x7fELF"
    # the next request is a verified hit: no warning, no compile
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        codegen.compile_function(demo("rel_demo"))
    assert caught == [] and codegen.stats().compiles == before + 1
    assert codegen.last_compile_was_cache_hit() is True
    assert not list((tmp_path / "cache").glob(".*"))


@needs_cc
def test_a_check_during_another_process_publish_waits_for_it(seeded, tmp_path, monkeypatch):
    """The state another process leaves between its two renames (the digest in place, the
    library not yet) is not a damaged cache: the check that fails is repeated under the publish
    lock, after the publisher has renamed its library into place, and finds a verified hit (no
    rebuild, no warning). Deterministic: the "publisher" (a thread holding the lock, as
    ``_build_verified`` does) finishes only once the first check has failed."""
    import threading

    lib, other = _copy_seed(seeded, tmp_path / "cache")
    staged = lib.with_name(f".{lib.stem}.{os.getpid()}.so.tmp")   # a live pid: not swept
    os.replace(lib, staged)                                  # the digest is there, the library not
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    first_check_failed, held = threading.Event(), threading.Event()
    real_verify = codegen.verify_library
    checks = []

    def verify(*args, **kw):
        problem = real_verify(*args, **kw)
        checks.append(problem)
        if problem is not None:
            first_check_failed.set()
        return problem

    monkeypatch.setattr(codegen, "verify_library", verify)

    def publisher():
        with codegen.publish_lock(tmp_path / "cache"):
            held.set()
            first_check_failed.wait(timeout=300)
            os.replace(staged, lib)

    t = threading.Thread(target=publisher)
    t.start()
    held.wait(timeout=300)
    before = codegen.stats().compiles
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            g = codegen.compile_function(demo("rel_demo"))
    finally:
        first_check_failed.set()
        t.join(timeout=300)
    assert checks == ["library missing", None]               # failed once, then the hit
    assert caught == [] and codegen.stats().compiles == before
    assert codegen.last_compile_was_cache_hit() is True
    assert float(g(0.3, -1.2)) == pytest.approx(hand(0.3, -1.2), rel=1e-14)
    assert not list((tmp_path / "cache").glob(".*"))         # the lock leaves no file behind


@needs_cc
def test_compiler_writing_nothing_stores_nothing(tmp_path, monkeypatch):
    """CC=true exits 0 and writes an empty file: that is not a library."""
    true = shutil.which("true")
    if true is None:
        pytest.skip("no `true` program")
    cache = tmp_path / "cache"
    monkeypatch.setenv("GNC_SYM_CACHE", str(cache))
    monkeypatch.setenv("CC", true)
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    f = demo("rel_cctrue")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = codegen.compile_function(f)
    assert g is f   # the CasADi VM: same numbers
    assert float(g(0.3, -1.2)) == pytest.approx(hand(0.3, -1.2), rel=1e-15)
    assert len(caught) == 1 and issubclass(caught[0].category, codegen.CodegenFallbackWarning)
    assert "no usable library" in str(caught[0].message)
    assert final_files(cache) == [] and not list(cache.glob(".*"))
    monkeypatch.delenv("CC")
    g = codegen.compile_function(f)
    assert g.is_a("External") and float(g(0.3, -1.2)) == pytest.approx(hand(0.3, -1.2), rel=1e-14)


def _fake_cc(tmp_path, body):
    script = tmp_path / "fakecc.sh"
    script.write_text("#!/bin/sh\n" + body)
    script.chmod(0o755)
    return str(script)


def test_compiler_error_is_one_line_with_the_log_on_disk(tmp_path, monkeypatch):
    cc = _fake_cc(tmp_path, 'echo "gen.c: In function f:" >&2\n'
                            'echo "gen.c:3:1: error: expected ; before }" >&2\n'
                            'echo "   3 | }" >&2\nexit 1\n')
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", cc)
    with pytest.raises(codegen.CompileError) as err:
        codegen.compile_function(demo("rel_ccfail"))
    msg = str(err.value)
    assert "\n" not in msg and "error: expected ;" in msg and "exit 1" in msg
    log = Path(msg.split("full log in '")[1].rstrip("'"))
    assert log.exists() and "   3 | }" in log.read_text()
    assert not list((tmp_path / "cache").glob("*.so")) and not list((tmp_path / "cache").glob(".*"))


def test_sweep_removes_dead_and_old_temporaries_only(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / f".gnc_a_0123.{dead.pid}.so.tmp").write_bytes(b"half")
    live = tmp_path / f".gnc_b_0123.{os.getpid()}.so.tmp"
    live.write_bytes(b"being written")
    old = tmp_path / f".gnc_c_0123.{os.getpid()}.so.tmp"
    old.write_bytes(b"old")
    os.utime(old, (time.time() - 2 * codegen.STALE_TEMP_AGE,) * 2)
    keep = tmp_path / "gnc_d_0123.so"
    keep.write_bytes(b"final")
    removed = codegen.sweep_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted(
        [f".gnc_a_0123.{dead.pid}.so.tmp", old.name])
    assert live.exists() and keep.exists()


@needs_cc
def test_sigkill_during_compile_leaves_nothing_usable_and_next_run_recovers(tmp_path):
    cache = tmp_path / "cache"
    started = tmp_path / "started"
    real = shlex_join(codegen.find_compiler())
    # a compiler that writes half a file under the output name, then hangs until killed
    cc = _fake_cc(tmp_path, textwrap.dedent(f"""\
        out=""; prev=""
        for a in "$@"; do [ "$prev" = "-o" ] && out="$a"; prev="$a"; done
        printf '\\177ELF half a library' > "$out"
        touch {started}
        sleep 3600
        exec {real} "$@"
        """))
    env = dict(os.environ, GNC_SYM_CACHE=str(cache), CC=cc)
    code = ("import casadi as ca\nfrom gnc_sym import codegen\n"
            "x, y = ca.SX.sym('x'), ca.SX.sym('y')\n"
            "codegen.compile_function(ca.Function('rel_kill', [x, y], "
            "[ca.sin(x) * y + ca.atan2(x, y)], ['x', 'y'], ['r']))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_until(started.exists, proc)       # no wall-time limit: pytest-timeout has it
        assert started.exists(), "the compile never started"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert final_files(cache) == []          # nothing under a final name
    assert list(cache.glob(".*.so.tmp"))      # the half file is a temporary...
    env["CC"] = real
    done = subprocess.run([sys.executable, "-c", code + "print(codegen.stats().compiles)"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "1" and done.stderr == ""
    assert not list(cache.glob(".*"))         # ...swept by the next run
    lib = next(cache.glob("gnc_rel_kill_*.so"))
    assert codegen.verify_library(lib, ["rel_kill"]) is None


def shlex_join(cmd):
    import shlex

    return shlex.join(cmd)


@needs_cc
def test_last_compile_was_cache_hit_follows_in_process_reuse_and_vm(tmp_path, monkeypatch):
    from gnc_sym import simulate as sim

    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    step = sim.rk4_step(ca.Function("rel_decay", [x], [-x]), 0.01)
    r1 = sim.simulate(step, [1.0], 7)
    assert codegen.last_compile_was_cache_hit() is False and r1.backend == "c"
    r2 = sim.simulate(step, [1.0], 7)          # reused from this process's run cache
    assert codegen.last_compile_was_cache_hit() is True
    sim.simulate(step, [1.0], 7, backend="vm")
    assert codegen.last_compile_was_cache_hit() is None
    sim.simulate(step, [1.0], 7)
    assert codegen.last_compile_was_cache_hit() is True
    # RK4 of x' = -x: x_N = (1 - h + h^2/2 - h^3/6 + h^4/24)^N
    h = 0.01
    g = 1 - h + h ** 2 / 2 - h ** 3 / 6 + h ** 4 / 24
    assert r2.x[-1, 0] == pytest.approx(g ** 7, rel=1e-14)


# -------------------------------------------------------------------------- all or nothing on disk

def test_atomic_write_keeps_nothing_when_the_block_fails(tmp_path):
    from gnc_sym import io as gio

    target = tmp_path / "out.csv"
    with pytest.raises(KeyboardInterrupt):
        with gio.atomic_write(target) as fh:
            fh.write("half a ro")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    gio.write_text_atomic(target, "a,b\n1,2\n")
    assert target.read_text() == "a,b\n1,2\n"
    with pytest.raises(gio.OutputExistsError):
        gio.write_text_atomic(target, "other\n")
    assert target.read_text() == "a,b\n1,2\n"
    gio.write_text_atomic(target, "other\n", force=True)
    assert target.read_text() == "other\n" and sorted(p.name for p in tmp_path.iterdir()) == [
        "out.csv"]


def test_output_errors_name_the_final_path_never_the_temporary(tmp_path):
    from gnc_sym import io as gio
    from gnc_sym.errors import OutputExistsError

    for bad, needle in ((tmp_path / "nodir" / "a.csv", "does not exist"),
                        (tmp_path, "is a folder")):
        with pytest.raises(OutputExistsError) as err:
            gio.write_text_atomic(bad, "x")
        assert str(bad) in str(err.value) and needle in str(err.value)
        assert ".tmp" not in str(err.value)
    assert list(tmp_path.iterdir()) == []
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputExistsError, match="is a file, not a folder"):
        gio.prepare_out_dir(f)


def test_to_csv_force_and_overwrite_alias(tmp_path):
    import numpy as np

    from gnc_sym.errors import OutputExistsError
    from gnc_sym.simulate import SimResult

    r = SimResult(t=np.array([0.0, 0.5]), x=np.array([[1.0, 2.0], [3.0, 4.0]]), names=["a", "b"],
                  dt=0.5)
    p = r.to_csv(tmp_path / "r.csv")
    assert p.read_text().splitlines() == ["t [s],a,b", "0,1,2", "0.5,3,4"]   # dt in s
    with pytest.raises(OutputExistsError):
        r.to_csv(p)
    r.to_csv(p, force=True)
    r.to_csv(p, overwrite=True)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.csv"]


def test_replace_tree_moves_the_manifest_last(tmp_path):
    from gnc_sym import io as gio

    src, dest = tmp_path / "src", tmp_path / "dest"
    (src / "figures").mkdir(parents=True)
    for name in ("solution.json", "report.md", "figures/a.png"):
        (src / name).write_text(name)
    dest.mkdir()
    (dest / "old.txt").write_text("old")
    order = []
    real = os.replace

    def spy(a, b):
        order.append(Path(b).name)
        return real(a, b)

    import unittest.mock

    with unittest.mock.patch.object(gio.os, "replace", spy):
        gio.replace_tree(src, dest, last=("solution.json",))
    assert order[-1] == "solution.json" and len(order) == 3
    assert (dest / "figures" / "a.png").read_text() == "figures/a.png" and not src.exists()
    # a missing destination is the staged folder, renamed
    src2 = tmp_path / "s2"
    src2.mkdir()
    (src2 / "x").write_text("x")
    gio.replace_tree(src2, tmp_path / "fresh")
    assert (tmp_path / "fresh" / "x").read_text() == "x"


def test_export_into_the_empty_working_folder(tmp_path, monkeypatch):
    """`codegen ... --out .` in an empty folder: an existing folder is never removed, so the files
    are moved in one by one; nothing is left beside it."""
    import casadi as ca

    work = tmp_path / "w"
    work.mkdir()
    monkeypatch.chdir(work)
    x = ca.SX.sym("x")
    f = ca.Function("rel_twice", [x], [2 * x], ["x"], ["y"])
    codegen.export_standalone(f, ".", "twice", codegen.example_main_source(f, "twice", ["x"]))
    assert sorted(p.name for p in work.iterdir()) == ["Makefile", "example.c", "twice.c",
                                                       "twice.h"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w"]


def test_json_has_null_with_a_reason_for_non_finite_numbers():
    import json

    import numpy as np

    from gnc_sym.io import to_jsonable

    doc = to_jsonable({"a": float("inf"), "b": np.float64("nan"), "c": [1.0, -np.inf],
                       "d": 2.5, "e": float("inf"), "e_reason": "never settled",
                       "z": complex(1, float("inf"))})
    text = json.dumps(doc, allow_nan=False)   # raises on NaN/Infinity
    assert json.loads(text) == {"a": None, "a_reason": "+infinite: no finite value exists",
                                "b": None, "b_reason": "not a number (NaN)", "c": [1.0, None],
                                "d": 2.5, "e": None, "e_reason": "never settled",
                                "z": [1.0, None]}


# -------------------------------------------------------------------------- SIGINT mid-run

_EXE = Path(sys.executable).with_name("gnc-sym")


def _wait_until(event, proc, poll=0.02):
    """Wait until ``event()`` is true or ``proc`` has ended, however long it takes: no test
    depends on how fast a loaded machine is (a hang is pytest-timeout's, by the test's name)."""
    while not event() and proc.poll() is None:
        time.sleep(poll)


def _interrupt(args, cwd, wait_for, env=None):
    """Start the CLI, wait until ``wait_for()`` is true (the run is under way), send SIGINT."""
    proc = subprocess.Popen([str(_EXE), *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_until(wait_for, proc)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate()
    return proc.returncode, out, err


def _partial_png(folder):
    return [p for p in Path(folder).rglob("*.png") if p.stat().st_size == 0
            or p.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n"]


@pytest.mark.skipif(not _EXE.exists(), reason="console script not installed")
def test_sigint_during_csv_write_leaves_no_partial_file(tmp_path):
    """SIGINT while the rows are written: no file under the final name, no temporary left."""
    started = tmp_path / "writing"
    code = textwrap.dedent(f"""\
        import signal, time
        from pathlib import Path
        from gnc_sym.io import atomic_write
        with atomic_write({str(tmp_path / 'o.csv')!r}) as fh:
            fh.write("t,x\\n0,1\\n")
            fh.flush()
            Path({str(started)!r}).touch()
            time.sleep(3600)
        """)
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    _wait_until(started.exists, proc)
    assert started.exists(), proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["writing"]


@pytest.mark.skipif(not _EXE.exists(), reason="console script not installed")
def test_sigint_during_simulate_leaves_no_partial_csv(tmp_path):
    """`simulate ins-kf --out o.csv` interrupted while the CSV is being written (its temporary
    exists): nothing under o.csv, no temporary left, one line, exit 130."""
    rc, out, err = _interrupt(["simulate", "ins-kf", "--steps", "60000", "--out", "o.csv"],
                              tmp_path, lambda: bool(list(tmp_path.glob(".o.tmp*"))))
    files = sorted(p.name for p in tmp_path.iterdir())
    if rc == 0:   # the write finished between the poll and the signal: the file is whole
        assert files == ["o.csv"] and len((tmp_path / "o.csv").read_text().splitlines()) == 60001
    else:
        assert rc == 130 and files == [], (rc, files, err)
        assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert "Traceback" not in err


@pytest.mark.skipif(not _EXE.exists(), reason="console script not installed")
def test_sigint_during_report_rendering(tmp_path):
    """SIGINT once the first figure is being rendered: no solution.json, no 0-byte or partial PNG
    under a final name, no ForkPoolWorker traceback, one line on stderr."""
    report = tmp_path / "R"

    def rendering():
        stage = list(tmp_path.glob(".R.tmp*"))
        return bool(stage) and any(stage[0].rglob("*.png"))

    rc, out, err = _interrupt(["solve", "--problem", "1", "--report", str(report)], tmp_path,
                              rendering)
    assert "ForkPoolWorker" not in err and "Traceback" not in err
    if rc == 0:
        assert (report / "solution.json").exists() and (report / "report.md").exists()
    else:
        assert rc == 130 and len(err.strip().splitlines()) == 1, err
        assert not (report / "solution.json").exists()
    if report.exists():
        assert _partial_png(report) == []
    assert not list(tmp_path.glob(".R.tmp*"))     # the staging folder went with the run


# -------------------------------------------------------------------------- one line on stderr

def _noisy(fail):
    def solve_all(problems, sets):
        import warnings

        import numpy as np

        from gnc_sym.errors import ParameterError

        warnings.warn("a cvxpy-like UserWarning", UserWarning)
        np.log(np.zeros(1))   # numpy RuntimeWarning: divide by zero
        os.write(2, b'CasADi - WARNING("a C-level notice")\n')
        sys.stderr.write("a Python-level stderr print\n")
        if fail:
            raise ParameterError("T", "must be > 0", -1)
        return {"params": {}}, {}
    return solve_all


@pytest.mark.parametrize("fail", [True, False])
def test_warnings_and_c_prints_are_held_back_unless_the_command_succeeds(fail, capfd,
                                                                          monkeypatch):
    from gnc_sym import cli

    import warnings

    monkeypatch.setattr(cli, "solve_all", _noisy(fail))
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        rc = cli.main(["solve", "--problem", "1", "--json"])
    err = capfd.readouterr().err
    if fail:
        assert rc == 2 and err == "gnc-sym: error: parameter 'T': must be > 0 (got -1)\n"
        assert shown == []
    else:
        assert rc == 0
        assert "a C-level notice" in err and "a Python-level stderr print" in err
        assert sorted(str(w.message) for w in shown) == [
            "a cvxpy-like UserWarning", "divide by zero encountered in log"]


def test_an_in_range_refusal_after_casadi_ran_is_one_line(tmp_path):
    """Va = 340 m/s passes the range but has no trim (CasADi's Newton ran and warned)."""
    p = subprocess.run([str(_EXE), "solve", "--problem", "2", "--set", "Va=340"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "'Va'" in p.stderr and "trim" in p.stderr


def test_ins_kf_nonfinite_report_names_step_runs_and_states():
    import numpy as np

    from gnc_sym.derivations import problem3
    from gnc_sym.errors import SimulationError

    t = np.arange(10) * 0.01
    nees = np.ones((3, 10))
    nees[2, 7:] = np.nan
    nees[1, 4:] = np.inf
    outputs = {"x_true": np.zeros((10, 9)), "kf_x": np.zeros((10, 9)), "nees": np.ones(10)}
    outputs["kf_x"][6:, 4] = np.nan    # run 0: kf's v (the 5th kf state) first, at step 6
    with pytest.raises(SimulationError) as err:
        problem3._nonfinite_report(nees, outputs, t)
    msg = str(err.value)
    assert "step 4 (t = 0.04 s)" in msg and "run(s) 1 of 3" in msg
    assert "step 6 (t = 0.06 s) in kf_v" in msg and "\n" not in msg


# -------------------------------------------------------------------------- names and places
# (issue 23, class 8): messages name the user's file, the cache works around what it finds

def test_home_unset_without_a_cache_variable_falls_back_to_tmp(monkeypatch, tmp_path):
    import tempfile

    for k in ("GNC_SYM_CACHE", "XDG_CACHE_HOME", "HOME"):
        monkeypatch.delenv(k, raising=False)

    def no_home():
        raise RuntimeError("Could not determine home directory")
    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    d = codegen.cache_dir()
    assert d == tmp_path / f"gnc_sym-cache-{os.getuid()}" and d.is_dir()


@needs_cc
def test_a_folder_under_the_library_or_temporary_name_is_worked_around(tmp_path, monkeypatch):
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("rel_dir", [x], [ca.sin(x) + 2 * x], ["x"], ["y"])
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "a"))
    codegen.compile_function(f)
    first = Path(codegen.stats().last_library)
    # the same library in a fresh cache whose final and temporary names are someone's folders
    b = tmp_path / "b"
    b.mkdir()
    (b / first.name).mkdir()
    (b / f".{first.stem}.{os.getpid()}.so.tmp").mkdir()
    monkeypatch.setenv("GNC_SYM_CACHE", str(b))
    codegen.compile_function(f)
    lib = Path(codegen.stats().last_library)
    assert lib.name == f"{first.stem}~1.so" and lib.is_file()
    assert (b / first.name).is_dir() and (b / f".{first.stem}.{os.getpid()}.so.tmp").is_dir()
    assert codegen.verify_library(lib, ["rel_dir"]) is None
    codegen.compile_function(f)
    assert Path(codegen.stats().last_library) == lib and codegen.last_compile_was_cache_hit()


def test_staging_folders_of_dead_processes_are_swept(tmp_path):
    dest = tmp_path / "rep"
    dead = tmp_path / ".rep.tmp999999999"
    alive = tmp_path / f".rep.tmp{os.getppid()}"
    other = tmp_path / ".other.tmp999999999"
    for d in (dead, alive, other):
        d.mkdir()
        (d / "f.txt").write_text("x")
    from gnc_sym.io import staging_dir

    with staging_dir(dest) as st:
        assert st.is_dir()
    assert not dead.exists() and alive.is_dir() and other.is_dir()


@needs_cc
def test_fmu_file_mode_follows_the_umask_and_errors_name_the_fmu(tmp_path, monkeypatch, capsys):
    import errno
    import stat
    import zipfile

    from gnc_sym import cli

    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "cache"))
    old = os.umask(0o022)
    try:
        out = tmp_path / "a.fmu"
        assert cli.main(["fmu", "ship-autopilot", "--out", str(out)]) == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o644
        os.umask(0o027)
        out2 = tmp_path / "b.fmu"
        assert cli.main(["fmu", "ship-autopilot", "--out", str(out2)]) == 0
        assert stat.S_IMODE(out2.stat().st_mode) == 0o640
    finally:
        os.umask(old)
    capsys.readouterr()

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(zipfile.ZipFile, "writestr", full)
    out3 = tmp_path / "c.fmu"
    assert cli.main(["fmu", "ship-autopilot", "--out", str(out3)]) == 2
    err = capsys.readouterr().err
    assert f"'{out3}'" in err and "No space left" in err and ".tmp" not in err
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != "" or p.name.startswith(".")) \
        == ["a.fmu", "b.fmu"]


def test_a_suite_started_with_sigint_ignored_gives_its_children_the_default(tmp_path):
    """A background job of a shell without job control (``pytest ... &``, nohup) starts with
    SIGINT ignored, and a child would inherit that: the Ctrl-C tests' CLI processes would not
    stop. tests/conftest.py gives the suite Python's handler back, so its children start with
    the default disposition and Python's KeyboardInterrupt, as from a terminal."""
    (tmp_path / "conftest.py").write_text((Path(__file__).parent / "conftest.py").read_text())
    (tmp_path / "test_probe.py").write_text(textwrap.dedent("""\
        import signal, subprocess, sys

        def test_child():
            code = "import signal; print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
            assert out.stdout.strip() == "True", out
        """))
    ignore = lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)   # noqa: E731
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
           "--rootdir", str(tmp_path), str(tmp_path / "test_probe.py")]
    got = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, preexec_fn=ignore,
                         timeout=600)
    assert got.returncode == 0 and "1 passed" in got.stdout, got.stdout + got.stderr
    # the probe can fail: without the conftest, the ignored SIGINT reaches the child
    (tmp_path / "conftest.py").unlink()
    got = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, preexec_fn=ignore,
                         timeout=600)
    assert got.returncode == 1 and "1 failed" in got.stdout, got.stdout + got.stderr
