"""gnc_sym.io against values typed here: files on disk byte for byte, a hand-written CSV, the
exact one-line refusals a user reads, sizes and durations worked by hand.

The machine runs as root (``os.access`` is always true there), so the unwritable-folder and
someone-else's-process paths are reached by monkeypatching ``os.access`` and ``os.kill``.
"""
import errno
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gnc_sym import io
from gnc_sym.errors import OutputExistsError, ParameterError


# ------------------------------------------------------------------------------ to_jsonable
def test_nonfinite_numbers_become_null_with_a_reason_beside_them():
    got = io.to_jsonable({"a": float("nan"), "b": -math.inf, "c": math.inf, "d": 1.5,
                          "e": np.float32("nan"), "f": True, "g": 3})
    assert got == {"a": None, "a_reason": "not a number (NaN)",
                   "b": None, "b_reason": "-infinite: no finite value exists",
                   "c": None, "c_reason": "+infinite: no finite value exists",
                   "d": 1.5, "e": None, "e_reason": "not a number (NaN)", "f": True, "g": 3}
    json.dumps(got, allow_nan=False)   # strict JSON


def test_the_producers_own_reason_is_kept():
    assert io.to_jsonable({"x": math.inf, "x_reason": "the loop is unstable"}) == \
        {"x": None, "x_reason": "the loop is unstable"}
    # a finite value never gets a reason key, even beside a key that looks like one
    assert io.to_jsonable({"y": 2.0}) == {"y": 2.0}


def test_arrays_complex_numpy_scalars_and_keys():
    got = io.to_jsonable({1: np.array([[1.0, 2.0], [3.0, 4.0]]), "z": 1 - 2j,
                          "zn": complex(math.nan, 1.0), "b": np.bool_(False), "i": np.int64(7),
                          "t": (1, [2.5, None, "s"])})
    assert got == {"1": [[1.0, 2.0], [3.0, 4.0]], "z": [1.0, -2.0], "zn": [None, 1.0],
                   "b": False, "i": 7, "t": [1, [2.5, None, "s"]]}
    assert type(got["b"]) is bool and type(got["i"]) is int
    assert type(io.to_jsonable(np.float64(0.25))) is float
    assert io.to_jsonable(np.array([np.inf])) == [None]


def test_result_keeps_data_out_of_the_answers_and_through_pickle():
    import copy
    import pickle

    r = io.Result({"a": 1}, data={"traj": [1, 2]})
    assert dict(r) == {"a": 1} and r.data == {"traj": [1, 2]}
    for c in (pickle.loads(pickle.dumps(r)), copy.deepcopy(r)):
        assert type(c) is io.Result and dict(c) == {"a": 1} and c.data == {"traj": [1, 2]}
    assert io.Result(b=2).data == {}


# ------------------------------------------------------------------------------ parameters
SPEC = {"T": (10.0, "positive", "s", "time constant"), "K": (0.1, "nonzero", "1/s", "gain")}


def test_resolve_params_defaults_overrides_and_refusals():
    assert io.resolve_params(SPEC) == {"T": 10.0, "K": 0.1}
    assert io.resolve_params(SPEC, {"T": "20"}) == {"T": 20.0, "K": 0.1}
    with pytest.raises(ParameterError) as e:
        io.resolve_params(SPEC, {"Tx": 1})
    assert str(e.value) == "parameter 'Tx': unknown parameter (known: T, K)"
    assert io.resolve_params(SPEC, {"Tx": 1}, strict=False) == {"T": 10.0, "K": 0.1}
    with pytest.raises(ParameterError) as e:
        io.resolve_params(SPEC, {"K": 0})
    assert str(e.value) == "parameter 'K': must be != 0 (got 0)"


RANGES = {"T": (1e-3, 1e5, "s", "a ship's Nomoto time constant"), "n": (0, 10, "", "count")}


@pytest.mark.parametrize("vals", [{"T": 1e-3, "n": 0}, {"T": 1e5, "n": 10}, {"T": -1e5, "n": -10},
                                  {"T": None, "n": 5}, {}])
def test_check_ranges_accepts_the_closed_range_of_the_magnitude(vals):
    assert io.check_ranges(vals, RANGES) is vals


def test_check_ranges_refusals_name_the_range_its_unit_and_why():
    with pytest.raises(ParameterError) as e:
        io.check_ranges({"T": 1e300}, RANGES)
    assert str(e.value) == ("parameter 'T': must satisfy 0.001 <= |T| <= 100000 s (a ship's "
                            "Nomoto time constant) (got 1e+300)")
    with pytest.raises(ParameterError) as e:
        io.check_ranges({"T": 9.99e-4}, RANGES)
    assert e.value.name == "T" and e.value.value == 9.99e-4
    with pytest.raises(ParameterError) as e:
        io.check_ranges({"T": 1.0, "n": -10.5}, RANGES)
    assert str(e.value) == "parameter 'n': must satisfy 0 <= |n| <= 10 (count) (got -10.5)"


# ------------------------------------------------------------------------------ budgets
def test_memory_budget_from_the_environment_or_half_the_memory(monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "12345")
    assert io.memory_budget() == 12345
    monkeypatch.setenv("GNC_SYM_MEMORY", "12k")          # not digits: ignored
    monkeypatch.setattr(os, "sysconf", {"SC_PHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}.__getitem__)
    assert io.memory_budget() == 2048000
    monkeypatch.delenv("GNC_SYM_MEMORY")

    def broken(_):
        raise ValueError("no such name")
    monkeypatch.setattr(os, "sysconf", broken)
    assert io.memory_budget() == 4294967296


@pytest.mark.parametrize("bad", [True, 2.5, 0, -3, "100", 1.0000001])
def test_check_steps_refuses_what_is_not_an_integer_of_at_least_one(bad, monkeypatch):
    # text is not a count either (a value the caller forgot to parse): refused by name
    monkeypatch.setenv("GNC_SYM_MEMORY", "1000")
    with pytest.raises(ParameterError) as e:
        io.check_steps(bad, 1, name="n_steps")
    assert str(e.value) == f"parameter 'n_steps': must be an integer >= 1 (got {bad!r})"


def test_check_steps_memory_limit_at_its_boundary(monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "1000")
    assert io.check_steps(None, 10) is None
    got = io.check_steps(100.0, 10)                    # 100 x 10 B = the whole budget
    assert got == 100 and type(got) is int
    assert io.check_steps(1, 10) == 1
    with pytest.raises(ParameterError) as e:
        io.check_steps(101, 10)
    assert str(e.value) == ("parameter 'steps': must be <= 100 on this machine (101 steps need "
                            "about 1.01e+03 B at 10 B per step; the budget is half the memory, "
                            "1e+03 B) (got 101)")
    assert io.check_steps(1000, 0) == 1000             # 0 B per step counts as 1 B
    with pytest.raises(ParameterError, match=r"must be <= 1000 on"):
        io.check_steps(1001, 0)
    assert io.check_steps(1, 5000) == 1                # more than the budget: still one step
    with pytest.raises(ParameterError, match=r"must be <= 1 on"):
        io.check_steps(2, 5000)


def test_check_steps_cap_with_and_without_why(monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "1000000")
    assert io.check_steps(50, 1, max_steps=50) == 50
    with pytest.raises(ParameterError) as e:
        io.check_steps(51, 1, max_steps=50.0, why="the Monte Carlo's work")
    assert str(e.value) == "parameter 'steps': must be <= 50 (the Monte Carlo's work) (got 51)"
    with pytest.raises(ParameterError) as e:
        io.check_steps(51, 1, max_steps=50)
    assert str(e.value) == "parameter 'steps': must be <= 50 (got 51)"
    # below the cap (not only at it) is accepted too: the rule is steps <= max_steps
    assert io.check_steps(1, 1, max_steps=50) == 1
    assert io.check_steps(49, 1, max_steps=50.0, why="the Monte Carlo's work") == 49


@pytest.mark.parametrize("env, want", [("", 600.0), ("30", 30.0), (" 2.5 ", 2.5), ("0.5", 0.5), ("abc", 600.0),
                                       ("-5", 600.0), ("0", 600.0), ("inf", 600.0),
                                       ("nan", 600.0)])
def test_time_limit(env, want, monkeypatch):
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", env)
    assert io.time_limit() == want


def test_time_limit_without_the_variable(monkeypatch):
    monkeypatch.delenv("GNC_SYM_TIME_LIMIT", raising=False)
    assert io.time_limit() == 600.0 == io.TIME_LIMIT_S


def test_check_work_limits_and_messages(monkeypatch):
    monkeypatch.setenv("GNC_SYM_MEMORY", "2048")
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "100")
    assert io.check_work("runs", "3 runs", nbytes=2048, seconds=100) is None
    assert io.check_work("runs", "3 runs", nbytes=1, seconds=50) is None
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "0.5")
    assert io.check_work("runs", "3 runs", nbytes=10) is None     # no time given: 0 s
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "100")
    with pytest.raises(ParameterError) as e:
        io.check_work("runs", "3 runs", nbytes=2049)
    assert str(e.value) == ("parameter 'runs': 3 runs need about 2 KiB; the limit is half the "
                            "memory, 2 KiB ($GNC_SYM_MEMORY)")
    with pytest.raises(ParameterError) as e:
        io.check_work("runs", "3 runs", seconds=150)
    assert str(e.value) == ("parameter 'runs': 3 runs would take about 2.5 min; the limit is "
                            "100 s (--force-large / force_large=True lifts it; $GNC_SYM_TIME_LIMIT)")
    with pytest.raises(ParameterError, match="about forever"):
        io.check_work("runs", "3 runs", seconds=math.nan)
    assert io.check_work("runs", "3 runs", seconds=1e9, force_large=True) is None
    with pytest.raises(ParameterError, match="need about"):      # memory is never lifted
        io.check_work("runs", "3 runs", nbytes=1e9, force_large=True)
    with pytest.raises(ParameterError):
        io.check_work("runs", "3 runs", nbytes=math.nan)


@pytest.mark.parametrize("s, text", [(172800, "2 days"), (172799, "48 h"), (7200, "2 h"),
                                     (7199, "120 min"), (120, "2 min"), (119, "119 s"),
                                     (0.5, "0.5 s"), (math.inf, "forever")])
def test_duration(s, text):
    assert io._duration(s) == text


@pytest.mark.parametrize("n, text", [(0, "0 B"), (1023, "1.02e+03 B"), (1024, "1 KiB"),
                                     (1536, "1.5 KiB"), (3 * 2 ** 20, "3 MiB"),
                                     (2 ** 30, "1 GiB"), (2 ** 40, "1 TiB"), (2 ** 50, "1 PiB"),
                                     (2 ** 60, "1.02e+03 PiB")])
def test_size(n, text):
    assert io._size(n) == text


# ------------------------------------------------------------------------------ output folders
def test_prepare_out_dir(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputExistsError) as e:
        io.prepare_out_dir(f)
    assert str(e.value) == f"output '{f}' is a file, not a folder"
    with pytest.raises(OutputExistsError):
        io.prepare_out_dir(f, force=True)
    d = tmp_path / "d"
    d.mkdir()
    assert io.prepare_out_dir(d) == d                    # empty: fine
    (d / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError) as e:
        io.prepare_out_dir(d)
    assert str(e.value) == f"output folder '{d}' is not empty; pass force=True to write into it"
    assert io.prepare_out_dir(d, force=True) == d and (d / "keep.txt").read_text() == "mine"
    new = tmp_path / "a" / "b"
    assert io.prepare_out_dir(new, create=False) == new and not (tmp_path / "a").exists()
    assert io.prepare_out_dir(str(new)) == new and new.is_dir()


def test_prepare_out_dir_names_the_nearest_existing_folder_that_is_not_writable(tmp_path,
                                                                                 monkeypatch):
    seen = []

    def access(p, mode):
        seen.append((Path(p), mode))
        return False
    monkeypatch.setattr(os, "access", access)
    new = tmp_path / "a" / "b" / "c"
    with pytest.raises(OutputExistsError) as e:
        io.prepare_out_dir(new)
    assert str(e.value) == (f"output folder '{new}' cannot be created ('{tmp_path}' is not "
                            "writable)")
    assert seen == [(tmp_path, os.W_OK)] and not (tmp_path / "a").exists()
    assert io.prepare_out_dir(tmp_path) == tmp_path      # it exists: no write check


# ------------------------------------------------------------------------------ output files
def test_check_output_file(tmp_path, monkeypatch):
    p = tmp_path / "out.csv"
    assert io.check_output_file(str(p)) == p
    p.write_text("old")
    with pytest.raises(OutputExistsError) as e:
        io.check_output_file(p)
    assert str(e.value) == f"file '{p}' exists; pass force=True to overwrite it"
    assert e.value.cli_message() == f"file '{p}' exists; use --force to overwrite it"
    with pytest.raises(OutputExistsError):
        io.refuse_existing_file(p)
    assert io.check_output_file(p, force=True) == p
    assert io.refuse_existing_file(p, force=True) is None
    with pytest.raises(OutputExistsError) as e:
        io.check_output_file(tmp_path, force=True)
    assert str(e.value) == f"output '{tmp_path}' is a folder, not a file"
    q = tmp_path / "missing" / "x.csv"
    with pytest.raises(OutputExistsError) as e:
        io.check_output_file(q)
    assert str(e.value) == f"cannot write '{q}': folder '{q.parent}' does not exist"
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != tmp_path)
    with pytest.raises(OutputExistsError) as e:
        io.check_output_file(tmp_path / "y.csv")
    assert str(e.value) == f"cannot write '{tmp_path / 'y.csv'}': folder '{tmp_path}' is not writable"


def test_write_text_atomic_writes_the_bytes_and_refuses_before_writing(tmp_path):
    p = tmp_path / "a.txt"
    assert io.write_text_atomic(str(p), "ψ = 1\n") == p
    assert p.read_bytes() == b"\xcf\x88 = 1\n"
    with pytest.raises(OutputExistsError):
        io.write_text_atomic(p, "new")
    assert p.read_bytes() == b"\xcf\x88 = 1\n"
    io.write_text_atomic(p, "é", force=True, encoding="latin-1")
    assert p.read_bytes() == b"\xe9"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_path_renames_on_success_and_deletes_on_failure(tmp_path):
    p = tmp_path / "fig.png"
    with io.atomic_path(p) as tmp:
        assert tmp == tmp_path / f".fig.tmp{os.getpid()}.png"
        assert not p.exists()
        tmp.write_bytes(b"new")
    assert p.read_bytes() == b"new" and not tmp.exists()
    for exc in (RuntimeError, KeyboardInterrupt):
        with pytest.raises(exc):
            with io.atomic_path(p, force=True) as tmp:
                tmp.write_bytes(b"half")
                raise exc("stop")
        assert p.read_bytes() == b"new" and not tmp.exists()
    with pytest.raises(OutputExistsError):
        with io.atomic_path(p):
            raise AssertionError("the block must not run")


def test_an_os_error_names_the_final_path_not_the_temporary_one(tmp_path):
    p = tmp_path / "x.dat"
    with pytest.raises(OSError) as e:
        with io.atomic_path(p):
            pass                                   # nothing written: the rename fails
    assert e.value.filename == str(p) and e.value.errno == errno.ENOENT
    assert e.value.strerror == os.strerror(errno.ENOENT)     # the temporary name nowhere
    assert ".tmp" not in str(e.value) and str(e.value) == \
        f"[Errno {errno.ENOENT}] {os.strerror(errno.ENOENT)}: '{p}'"
    with pytest.raises(OSError) as e:
        with io.atomic_write(p, mode="r"):         # the temporary file cannot be opened
            pass
    assert e.value.filename == str(p) and e.value.errno == errno.ENOENT
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_passes_mode_and_open_arguments(tmp_path):
    p = tmp_path / "b.bin"
    with io.atomic_write(p, mode="wb") as fh:
        fh.write(b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    q = tmp_path / "c.csv"
    with io.atomic_write(q, newline="\r\n") as fh:
        fh.write("a\nb\n")
    assert q.read_bytes() == b"a\r\nb\r\n"
    with pytest.raises(OutputExistsError):           # by default an existing file is kept
        with io.atomic_write(q):
            raise AssertionError("the block must not run")
    assert q.read_bytes() == b"a\r\nb\r\n"


# ------------------------------------------------------------------------------ folders
def _tree(root, files):
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def _contents(root):
    return {p.relative_to(root).as_posix(): p.read_text() for p in root.rglob("*") if p.is_file()}


def test_replace_tree_into_a_missing_folder_is_one_rename(tmp_path):
    src, dest = tmp_path / "src", tmp_path / "dest"
    _tree(src, {"a.txt": "A", "sub/b.txt": "B"})
    assert io.replace_tree(src, str(dest)) == dest
    assert _contents(dest) == {"a.txt": "A", "sub/b.txt": "B"} and not src.exists()


def test_replace_tree_into_an_existing_folder_file_by_file_manifest_last(tmp_path, monkeypatch):
    src, dest = tmp_path / "src", tmp_path / "dest"
    _tree(src, {"MANIFEST": "M", "z.txt": "Z", "sub/b.txt": "B", "a.txt": "A",
                "deep/er/c.txt": "C"})
    _tree(dest, {"mine.txt": "keep", "a.txt": "old"})
    order = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (order.append(Path(b).relative_to(dest)
                                                                  .as_posix()), real(a, b)))
    io.replace_tree(src, dest, last=("MANIFEST",))
    assert order == ["a.txt", "deep/er/c.txt", "sub/b.txt", "z.txt", "MANIFEST"]
    assert _contents(dest) == {"MANIFEST": "M", "z.txt": "Z", "sub/b.txt": "B", "a.txt": "A",
                               "deep/er/c.txt": "C", "mine.txt": "keep"}
    assert not src.exists()


def test_replace_tree_falls_back_to_file_by_file_when_rename_fails(tmp_path, monkeypatch):
    src, dest = tmp_path / "src", tmp_path / "new" / "dest"
    _tree(src, {"a.txt": "A", "sub/b.txt": "B"})

    def no_rename(a, b):
        raise OSError(errno.EXDEV, "Invalid cross-device link")
    monkeypatch.setattr(os, "rename", no_rename)
    assert io.replace_tree(src, dest) == dest
    assert _contents(dest) == {"a.txt": "A", "sub/b.txt": "B"} and not src.exists()


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture
def living():
    """A child process that dies of any signal but 0 (SIGHUP at its default, even under nohup)."""
    import signal

    p = subprocess.Popen(["sleep", "60"],
                         preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    yield p
    p.kill()
    p.wait()


def test_pid_alive(living, monkeypatch):   # living first: torn down after the patch
    assert io._pid_alive(os.getpid()) is True
    assert io._pid_alive(_dead_pid()) is False
    assert io._pid_alive(living.pid) is True
    assert living.poll() is None                  # asked with signal 0: nothing was sent

    def eperm(pid, sig):
        raise PermissionError(errno.EPERM, "Operation not permitted")
    monkeypatch.setattr(os, "kill", eperm)
    assert io._pid_alive(12345) is True           # exists, someone else's


def _dead_staging(tmp_path):
    """``tmp_path/out``'s staging folder left by a dead process, with a file in a subfolder."""
    stale = tmp_path / f".out.tmp{_dead_pid()}"
    (stale / "sub").mkdir(parents=True)
    (stale / "sub" / "f").write_text("x")
    return tmp_path / "out", stale


def test_sweep_stale_staging_removes_only_dead_processes_folders(tmp_path, living):
    dest, stale = _dead_staging(tmp_path)
    dead = int(stale.name.removeprefix(".out.tmp"))
    mine = tmp_path / f".out.tmp{os.getpid()}"
    mine.mkdir()
    alive = tmp_path / f".out.tmp{living.pid}"
    alive.mkdir()
    afile = tmp_path / f".out.tmp{dead + 1}"
    afile.write_text("a file, not a staging folder")
    other = tmp_path / f".other.tmp{dead}"
    other.mkdir()
    suffixed = tmp_path / f".out.tmp{dead}x"
    suffixed.mkdir()
    link = tmp_path / f".out.tmp{dead + 2}"
    link.symlink_to(other)
    assert io.sweep_stale_staging(str(dest)) == [stale]
    assert not stale.exists()
    assert all(p.exists() for p in (mine, alive, afile, other, suffixed, link))
    assert io.sweep_stale_staging(tmp_path / "no" / "such" / "out") == []
    assert living.poll() is None


def test_file_mode_is_base_less_the_umask_and_keeps_the_umask():
    old = os.umask(0o027)
    try:
        assert io.file_mode() == 0o640
        assert io.file_mode(0o777) == 0o750
        assert os.umask(0o027) == 0o027
        os.umask(0)
        assert io.file_mode() == 0o666                # rw for everyone less nothing
        os.umask(0o022)
        assert io.file_mode() == 0o644
    finally:
        os.umask(old)


def test_staging_dir_beside_dest_removed_after_and_on_failure(tmp_path):
    dest = tmp_path / "p" / "q" / "out"              # two missing levels: created
    stale = tmp_path / "p" / "q" / f".out.tmp{_dead_pid()}"
    with io.staging_dir(str(dest)) as tmp:
        assert tmp == tmp_path / "p" / "q" / f".out.tmp{os.getpid()}" and tmp.is_dir()
        assert list(tmp.iterdir()) == []
        (tmp / "f").write_text("x")
        stale.mkdir()
    assert not tmp.exists() and stale.exists()
    (tmp / "left").mkdir(parents=True)             # a folder of this pid left before: emptied
    with pytest.raises(RuntimeError):
        with io.staging_dir(dest) as tmp2:
            assert tmp2 == tmp and list(tmp2.iterdir()) == []
            assert not stale.exists()              # the dead process's folder was swept
            raise RuntimeError("stop")
    assert not tmp.exists() and not dest.exists()


def test_staging_then_replace_tree_the_usual_pair(tmp_path):
    # the block moves the staging folder away itself: leaving the block is still clean
    dest = tmp_path / "run"
    with io.staging_dir(dest) as tmp:
        _tree(tmp, {"a.csv": "1", "MANIFEST": "m"})
        io.replace_tree(tmp, dest, last=("MANIFEST",))
    assert _contents(dest) == {"a.csv": "1", "MANIFEST": "m"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_staging_dir_that_cannot_be_made_names_dest(tmp_path, monkeypatch):
    dest = tmp_path / "out"
    real = Path.mkdir

    def mkdir(self, *a, **k):
        if self.name.startswith(".out.tmp"):
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real(self, *a, **k)
    monkeypatch.setattr(Path, "mkdir", mkdir)
    with pytest.raises(OSError) as e:
        with io.staging_dir(dest):
            raise AssertionError("the block must not run")
    assert e.value.filename == str(dest) and e.value.errno == errno.EACCES


# ------------------------------------------------------------------------------ CSV
def test_read_csv_of_a_hand_written_table(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t [s], x ,psi [rad],a],v [m/s]\n0,1,2,3,4\n0.5,-1e-3,2.5,6,7\n")
    cols, units = io.read_csv(p)
    assert list(cols) == ["t", "x", "psi", "a]", "v"]
    assert units == {"t": "s", "x": "", "psi": "rad", "a]": "", "v": "m/s"}
    np.testing.assert_array_equal(cols["t"], [0.0, 0.5])
    np.testing.assert_array_equal(cols["x"], [1.0, -1e-3])
    np.testing.assert_array_equal(cols["psi"], [2.0, 2.5])
    np.testing.assert_array_equal(cols["v"], [4.0, 7.0])


def test_read_csv_of_one_row(tmp_path):
    p = tmp_path / "one.csv"
    p.write_text("t [s],x\n1.5,2\n")
    cols, units = io.read_csv(str(p))
    assert cols["t"].shape == (1,) and cols["t"][0] == 1.5 and cols["x"][0] == 2.0
    assert units == {"t": "s", "x": ""}


# ------------------------------------------------------------------------------ slower imports last
# (SymPy, matplotlib: a mutant killed earlier stops the run before they load)
def test_sympy_values_and_other_objects():
    import sympy as sp

    x = sp.Symbol("x")
    assert io.to_jsonable(sp.Rational(1, 4)) == 0.25
    assert type(io.to_jsonable(sp.Integer(3))) is float
    assert io.to_jsonable(sp.Matrix([[1, x], [sp.Rational(1, 2), 2]])) == [[1.0, "x"], [0.5, 2.0]]
    assert io.to_jsonable(x ** 2 + 1) == "x**2 + 1"
    assert io.to_jsonable(sp.I) == "I"   # a number, not real: its text

    class WithDict:
        def as_dict(self):
            return {"k": np.array([1.0])}

    class Plain:
        def __str__(self):
            return "plain!"

    assert io.to_jsonable(WithDict()) == {"k": [1.0]}
    assert io.to_jsonable(Plain()) == "plain!"
    assert io.to_jsonable(None) is None and io.to_jsonable("s") == "s"


def test_savefig_atomic_infers_the_format_from_the_suffix(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2, 1))
    try:
        png = io.savefig_atomic(fig, tmp_path / "f.png", dpi=50)
        svg = io.savefig_atomic(fig, str(tmp_path / "f.svg"))
        with pytest.raises(OutputExistsError):
            io.savefig_atomic(fig, png)
    finally:
        plt.close(fig)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(data[16:20], "big") == 100 and int.from_bytes(data[20:24], "big") == 50
    assert svg == tmp_path / "f.svg" and b"<svg" in svg.read_bytes()[:400]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["f.png", "f.svg"]


def test_sweep_stale_staging_when_another_sweeper_removed_the_folder_first(tmp_path, monkeypatch):
    # two runs sweeping the same folder at once: the second finds the stale folder gone between
    # listing it and removing it; that is no error (the folder is gone, as wanted)
    dest, stale = _dead_staging(tmp_path)
    real = io._pid_alive

    def racing(pid):           # the other sweeper removes the folder as this one checks the pid
        shutil.rmtree(stale)
        return real(pid)
    monkeypatch.setattr(io, "_pid_alive", racing)
    assert io.sweep_stale_staging(dest) == [stale]
    assert not stale.exists()
