"""gnc_sym.resultcache against values built without it (issue 24, mutation score).

Independent values: keys and digests by ``hashlib`` over bytes and JSON text written out by hand,
entry files written by hand (first line ``{"key", "sha256"}``, then the payload), the JSON file on
disk read back with ``json``, array bytes by ``numpy`` and ``base64``. Every test is cheap (no
model, no compiler).
"""
import base64
import hashlib
import json
import math
import platform
from importlib import metadata

import numpy as np
import pytest
import sympy as sp

from gnc_sym import codegen, resultcache as rc


@pytest.fixture
def on(result_cache_on):
    """The result cache on, in a fresh folder (tests/conftest.py)."""
    return result_cache_on


@pytest.fixture
def fixed_key(monkeypatch):
    """A source digest and library versions fixed by hand, so keys can be worked out in JSON."""
    monkeypatch.setattr(rc, "source_digest", lambda: "SRC")
    monkeypatch.setattr(rc, "_versions", lambda: {"python": "3"})


def _counts():
    s = rc.stats()
    return (s.hits, s.computed, s.rejected, s.not_stored)


def _write_entry(path, key, payload_text, digest=None):
    """An entry file written by hand: the head line, then the payload text."""
    digest = hashlib.sha256(payload_text.encode()).hexdigest() if digest is None else digest
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"key": key, "sha256": digest}) + "\n" + payload_text)


# -- switches and counters ---------------------------------------------------------------------

@pytest.mark.parametrize("value", ["off", "OFF", " off ", "0", "no", "false", "False"])
def test_the_cache_is_off_for_each_spelling(value, monkeypatch):
    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", value)
    assert rc.enabled() is False


@pytest.mark.parametrize("value", ["on", "1", "yes", "", "offline"])
def test_the_cache_is_on_otherwise(value, monkeypatch):
    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", value)
    assert rc.enabled() is True


def test_reset_zeroes_every_counter(on):
    rc.stats().hits, rc.stats().computed, rc.stats().rejected, rc.stats().not_stored = 1, 2, 3, 4
    rc.reset_stats()
    assert _counts() == (0, 0, 0, 0)


def test_off_counts_each_computation(monkeypatch):
    monkeypatch.setenv("GNC_SYM_RESULT_CACHE", "off")
    rc.reset_stats()
    assert [rc.cached("t.off", None, lambda: 7) for _ in range(3)] == [7, 7, 7]
    assert _counts() == (0, 3, 0, 0)


# -- the key: package source, versions, kind, inputs ------------------------------------------

def test_source_digest_is_sha256_of_the_names_and_bytes(tmp_path, monkeypatch):
    a, b = tmp_path / "a.py", tmp_path / "b.c"
    a.write_bytes(b"X = 1\n")
    b.write_bytes(b"int x;\n")
    monkeypatch.setattr(rc, "_source_files", lambda: [("gnc_sym/a.py", a), ("gnc_sym/t/b.c", b)])
    rc.reset_stats()
    want = hashlib.sha256(b"gnc_sym/a.py\0X = 1\n\0gnc_sym/t/b.c\0int x;\n\0").hexdigest()
    assert rc.source_digest() == want
    a.write_bytes(b"X = 2\n")        # computed once per process: the old digest until a reset
    assert rc.source_digest() == want
    rc.reset_stats()
    assert rc.source_digest() != want
    rc.reset_stats()


def test_source_files_are_the_package_files_and_their_data_sorted_without_bytecode():
    files = rc._source_files()
    names = [n for n, _ in files]
    assert names == sorted(set(names)) and len(names) == len(files)
    assert "gnc_sym/templates/fmi2_wrapper.c" in names          # package data (C templates)
    assert "gnc_sym/resultcache.py" in names and "gnc_sym.models/registry.py" in names
    assert not [n for n in names if n.endswith((".pyc", ".so")) or "__pycache__" in n]
    for name, path in files[:5] + files[-5:]:
        assert path.is_file() and path.as_posix().endswith(name.split("/", 1)[1])


def test_versions_name_python_and_each_library(monkeypatch):
    monkeypatch.setattr(rc, "_VERSIONS", None)
    monkeypatch.setattr(rc, "_VERSIONED", ("numpy", "sympy", "no-such-dist-gnc-sym"))
    v = rc._versions()
    assert v == {"python": platform.python_version(), "numpy": metadata.version("numpy"),
                 "sympy": sp.__version__, "no-such-dist-gnc-sym": None}
    monkeypatch.setattr(rc, "_VERSIONED", ())
    assert rc._versions() is v                              # computed once per process


def test_entry_key_is_sha256_of_the_json_written_by_hand(fixed_key):
    text = '{"format":3,"inputs":{"d":[["n",{"f":"1.5"}]]},"kind":"k.x","source":"SRC",' \
           '"versions":{"python":"3"}}'
    assert rc.entry_key("k.x", {"n": 1.5}) == hashlib.sha256(text.encode()).hexdigest()
    assert rc.entry_key("k.y", {"n": 1.5}) != rc.entry_key("k.x", {"n": 1.5})


def test_entry_path_names_the_kind_safely_and_keeps_24_hex_digits(on):
    key = "0123456789abcdef" * 4
    p = rc.entry_path("a/b c:d.e-f_g", key)
    assert p == on / "results" / "a_b_c_d.e-f_g_0123456789abcdef01234567.json"


# -- encoding: the forms on disk ---------------------------------------------------------------

def test_encoded_forms_are_the_documented_ones():
    assert rc.encode(None) is None and rc.encode(True) is True and rc.encode(False) is False
    assert rc.encode("s") == "s" and rc.encode(-3) == -3
    assert rc.encode(0.1) == {"f": "0.1"} and rc.encode(-0.0) == {"f": "-0.0"}
    assert rc.encode(1.5 - 2j) == {"c": ["1.5", "-2.0"]}
    assert rc.encode([1, (2, "a")]) == [1, {"t": [2, "a"]}]
    assert rc.encode({"k": 1, 2: None}) == {"d": [["k", 1], [2, None]]}
    x = sp.Symbol("x")
    assert rc.encode(x + 1) == {"s": "Add(Symbol('x'), Integer(1))"}
    assert rc.encode(sp.Matrix([[x, 2, 3]])) == {
        "M": [["Symbol('x')", "Integer(2)", "Integer(3)"]], "shape": [1, 3], "immutable": False}
    assert rc.encode(sp.ImmutableMatrix([[1], [x]]))["immutable"] is True
    assert rc.encode(sp.ImmutableMatrix([[1], [x]]))["M"] == [["Integer(1)"], ["Symbol('x')"]]


def test_an_array_is_its_c_order_bytes_dtype_and_shape():
    a = np.asfortranarray(np.arange(6, dtype="<i4").reshape(2, 3))
    enc = rc.encode(a)
    want = np.array([0, 1, 2, 3, 4, 5], dtype="<i4").tobytes()   # C order, by hand
    assert base64.b64decode(enc["a"]) == want
    assert enc["dtype"] == "<i4" and enc["shape"] == [2, 3]
    g = rc.encode(np.float32(0.5))
    assert base64.b64decode(g["g"]) == np.array([0.5], dtype="<f4").tobytes()
    assert g["dtype"] == "<f4" and set(g) == {"g", "dtype"}


def test_what_cannot_be_encoded_is_refused():
    with pytest.raises(TypeError, match="object arrays"):
        rc.encode(np.array([1, "a"], dtype=object))
    with pytest.raises(TypeError, match="set is not cacheable"):
        rc.encode({1, 2})
    with pytest.raises(TypeError):
        rc.encode([1, object()])


def test_decode_of_hand_written_forms():
    assert rc.decode({"c": ["1.5", "-2.0"]}) == complex(1.5, -2.0)
    assert rc.decode({"t": [1, {"f": "0.25"}]}) == (1, 0.25)
    assert rc.decode({"d": [[{"t": [1, 2]}, "v"]]}) == {(1, 2): "v"}
    raw = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]).tobytes()
    a = rc.decode({"a": base64.b64encode(raw).decode(), "dtype": "<f8", "shape": [2, 3]})
    assert a.shape == (2, 3) and a[1, 0] == 4.0 and a[0, 2] == 3.0 and a.flags.writeable
    g = rc.decode({"g": base64.b64encode(np.array([7], "<i2").tobytes()).decode(),
                   "dtype": "<i2"})
    assert type(g) is np.int16 and g == 7
    m = rc.decode({"M": [["Integer(1)", "Symbol('y')"], ["Integer(3)", "Integer(4)"]],
                   "shape": [2, 2], "immutable": True})
    assert type(m) is sp.ImmutableDenseMatrix and m[0, 1] == sp.Symbol("y") and m[1, 0] == 3
    m = rc.decode({"M": [["Integer(1)"], ["Integer(2)"]], "shape": [2, 1], "immutable": False})
    assert type(m) is sp.MutableDenseMatrix and m.shape == (2, 1)
    for rows, shape in (([[], []], (2, 0)), ([], (0, 0)), ([], (0, 4))):
        m = rc.decode({"M": rows, "shape": list(shape), "immutable": False})
        assert m.shape == shape
    with pytest.raises(ValueError, match="unknown cache encoding"):
        rc.decode({"zz": 1})


def test_round_trip_of_empty_and_odd_shapes():
    for v in (sp.Matrix(2, 0, []), sp.Matrix(0, 3, []), sp.ImmutableMatrix(1, 0, []),
              np.zeros((0, 4)), np.array(3.0), (), {}, [], np.bool_(True), np.int8(-5)):
        back = rc.decode(json.loads(json.dumps(rc.encode(v))))
        assert type(back) is type(v)
        assert getattr(back, "shape", None) == getattr(v, "shape", None)


def test_same_is_strict_about_types_bits_and_forms():
    x = sp.Symbol("x")
    assert rc._same(1.0, 1.0) and not rc._same(1.0, 1)
    assert not rc._same(0.0, -0.0) and not rc._same(-0.0, 0.0)        # both orders
    assert not rc._same(0.5, 0.25) and not rc._same(0.25, 0.5)
    assert rc._same(math.nan, math.nan)
    a = np.array([1.0, 2.0])
    assert rc._same(a, a.copy())
    assert not rc._same(a, a.astype(np.float32)) and not rc._same(a.astype(np.float32), a)
    assert not rc._same(a, a.reshape(2, 1)) and not rc._same(a.reshape(2, 1), a)
    z8, zf = np.zeros(2, dtype=np.int64), np.zeros(2)         # the same bytes, other dtypes
    assert not rc._same(z8, zf) and not rc._same(zf, z8)
    # the same scalar type and bytes, another dtype (a day, a second): not the same value
    assert not rc._same(np.datetime64(1, "s"), np.datetime64(1, "D"))
    assert not rc._same(np.datetime64(1, "D"), np.datetime64(1, "s"))
    assert not rc._same(a, np.array([1.0, 2.0000000000000004]))
    assert rc._same(np.float64(1), np.float64(1)) and not rc._same(np.float64(1), np.float64(2))
    assert not rc._same(np.float32(1), np.float32(1).astype(np.float16))
    assert not rc._same([1, 2], [1, 2, 3]) and not rc._same([1, 2], [1, 3]) and rc._same([], [])
    assert not rc._same((1.0,), (-0.0,))
    assert rc._same({"a": 1, "b": 2}, {"a": 1, "b": 2})
    assert not rc._same({"a": 1, "b": 2}, {"b": 2, "a": 1})       # the order is kept
    assert not rc._same({"a": 1}, {"a": 1, "b": 2}) and not rc._same({"a": 1}, {"a": 2})
    assert not rc._same({"a": 1}, {"b": 1}) and not rc._same({"b": 1}, {"a": 1})
    assert rc._same(sp.Matrix([[x, 1]]), sp.Matrix([[x, 1]]))
    assert not rc._same(sp.Matrix([[x, 1]]), sp.Matrix([[x], [1]]))
    assert not rc._same(sp.Matrix([[x, 1]]), sp.Matrix([[x, 2]]))
    assert not rc._same(sp.Float(2.0), sp.Integer(2)) and rc._same(x + 1, 1 + x)
    assert not rc._same(x, sp.Symbol("y"))
    assert rc._same("a", "a") and not rc._same("a", "b")


# -- entries on disk -------------------------------------------------------------------------

def test_the_file_on_disk_is_the_key_digest_and_payload(on):
    value = {"y": [0.5, -0.0], "n": 3}
    got = rc.cached("t.disk", {"q": 1}, lambda: value)
    assert got is value
    (path,) = (on / "results").glob("t.disk_*.json")
    key = rc.entry_key("t.disk", {"q": 1})
    assert path.name == f"t.disk_{key[:24]}.json"
    head, payload = path.read_text().split("\n", 1)
    assert json.loads(head) == {"key": key, "sha256": hashlib.sha256(payload.encode()).hexdigest()}
    assert payload == '{"d":[["y",[{"f":"0.5"},{"f":"-0.0"}]],["n",3]]}'
    assert _counts() == (0, 1, 0, 0)


def test_a_hand_built_entry_is_loaded_not_computed(on, fixed_key):
    key = rc.entry_key("t.hand", [2])
    _write_entry(rc.entry_path("t.hand", key), key, '{"t":[{"f":"0.125"},"z"]}')
    seen = []

    def check(v):
        seen.append(v)
        return 1                                  # truthy, not True
    got = rc.cached("t.hand", [2], lambda: pytest.fail("computed"), check)
    assert got == (0.125, "z") and seen == [(0.125, "z")]
    assert _counts() == (1, 0, 0, 0)
    assert rc.cached("t.hand", [2], lambda: pytest.fail("computed"), check) is got   # memo
    assert len(seen) == 1 and _counts() == (1, 0, 0, 0)


def test_a_loaded_entry_without_a_check_is_used(on, fixed_key):
    key = rc.entry_key("t.nocheck", None)
    _write_entry(rc.entry_path("t.nocheck", key), key, '[1,2]')
    assert rc.cached("t.nocheck", None, lambda: pytest.fail("computed")) == [1, 2]


def test_a_computed_value_that_fails_its_check_is_returned_but_not_stored(on):
    """Stored, it would be rejected with a warning and recomputed on every later run."""
    seen = []
    for _ in range(2):
        assert rc.cached("t.tight", None, lambda: 1.0, lambda v: seen.append(v) or False) == 1.0
    assert seen == [1.0, 1.0] and not (on / "results").exists() and _counts() == (0, 2, 0, 2)
    rc.reset_stats()
    assert rc.cached("t.ok", None, lambda: 2.0, lambda v: v == 2.0) == 2.0
    assert _counts() == (0, 1, 0, 0) and len(list((on / "results").rglob("*"))) >= 1


@pytest.mark.parametrize("head_payload, reason", [
    (None, "written for another key"),
    ("[1, 2]\n[1]", "written for another key"),
    ("{not json\n[1]", r"unreadable \(JSONDecodeError\)"),
    (b"\xff\xfe\n[1]", r"unreadable \(UnicodeDecodeError\)"),
    ("digest", "SHA-256 does not match"),
    ("undecodable", r"does not decode \(ValueError\)"),
])
def test_each_damage_is_rejected_with_its_reason_and_rewritten(on, fixed_key, head_payload, reason):
    key = rc.entry_key("t.bad", 1)
    path = rc.entry_path("t.bad", key)
    if head_payload is None:
        _write_entry(path, "f" * 64, "[1]")
    elif head_payload == "digest":
        _write_entry(path, key, "[1]", digest=hashlib.sha256(b"[2]").hexdigest())
    elif head_payload == "undecodable":
        _write_entry(path, key, '{"zz":1}')
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.write_bytes if isinstance(head_payload, bytes) else path.write_text)(head_payload)
    with pytest.warns(codegen.CacheRebuildWarning, match=reason):
        assert rc.cached("t.bad", 1, lambda: [9.5]) == [9.5]
    assert _counts() == (0, 1, 1, 0)
    head, payload = path.read_text().split("\n", 1)    # rewritten whole, sound
    assert payload == '[{"f":"9.5"}]' and json.loads(head)["key"] == key


def test_a_failed_or_raising_check_rejects_the_entry(on, fixed_key):
    key = rc.entry_key("t.chk", None)
    path = rc.entry_path("t.chk", key)
    _write_entry(path, key, '{"f":"2.0"}')
    with pytest.warns(codegen.CacheRebuildWarning, match="failed its numeric check"):
        assert rc.cached("t.chk", None, lambda: 3.0, lambda v: v == 3.0) == 3.0
    assert _counts() == (0, 1, 1, 0)
    rc.reset_stats()
    _write_entry(path, key, '{"f":"2.0"}')

    def boom(v):
        raise ArithmeticError("no point")
    with pytest.warns(codegen.CacheRebuildWarning, match="its check raised ArithmeticError: no point"):
        assert rc.cached("t.chk", None, lambda: 3.0, boom) == 3.0
    assert _counts() == (0, 1, 1, 1)     # the fresh value cannot pass the check either: not stored


def test_a_value_that_does_not_come_back_exactly_is_not_stored(on):
    calls = []
    for _ in range(2):                      # a sparse matrix decodes as a dense one: not exact
        v = rc.cached("t.sparse", None, lambda: calls.append(1) or sp.SparseMatrix([[1, 0]]))
        assert v == sp.SparseMatrix([[1, 0]])
    assert len(calls) == 2 and not (on / "results").exists() and _counts() == (0, 2, 0, 2)
    rc.reset_stats()
    for _ in range(2):                      # nor one that cannot be encoded at all
        assert rc.cached("t.set", None, lambda: calls.append(1) or {1, 2}) == {1, 2}
    assert len(calls) == 4 and _counts() == (0, 2, 0, 2)


def test_a_matrix_without_rows_and_a_0d_array_come_back_with_their_shape(on):
    # a bug until FORMAT 2: the rows alone gave a 0 x 3 matrix back as 0 x 0, and reshape([])
    # a 0-d array as shape (1,); the exactness check then kept them out of the cache
    for v, shape in ((sp.Matrix(0, 3, []), (0, 3)), (sp.ImmutableMatrix(0, 2, []), (0, 2)),
                     (np.array(3.0), ())):
        assert rc.decode(json.loads(json.dumps(rc.encode(v)))).shape == shape
    calls = []
    for _ in range(2):
        rc.reset_stats()
        assert rc.cached("t.m03", None, lambda: calls.append(1) or sp.Matrix(0, 3, [])).shape \
            == (0, 3)
    assert len(calls) == 1 and _counts() == (1, 0, 0, 0)


def test_a_stored_value_is_memoised_for_the_process(on):
    calls = []
    first = rc.cached("t.memo", None, lambda: calls.append(1) or [1.0])
    for f in (on / "results").glob("t.memo_*.json"):
        f.unlink()                          # the memo answers without the file
    assert rc.cached("t.memo", None, lambda: calls.append(1) or [2.0]) is first
    assert len(calls) == 1 and _counts() == (0, 1, 0, 0)


def test_a_folder_that_cannot_be_written_costs_the_cache_not_the_value(on):
    on.mkdir(parents=True)
    (on / "results").write_text("a file where the folder should be")   # mkdir fails (root too)
    calls = []
    for _ in range(2):
        assert rc.cached("t.ro", None, lambda: calls.append(1) or 4.5) == 4.5
    assert len(calls) == 2 and _counts() == (0, 2, 0, 2)


def test_counters_of_a_new_process_start_at_zero():
    assert rc.ResultCacheStats() == rc.ResultCacheStats(hits=0, computed=0, rejected=0,
                                                        not_stored=0)
    s = rc.ResultCacheStats()
    assert (s.hits, s.computed, s.rejected, s.not_stored) == (0, 0, 0, 0)


def test_no_cache_folder_at_all_counts_each_computation_once(on, tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("GNC_SYM_CACHE", str(blocker / "cache"))   # cache_dir() raises OSError
    assert [rc.cached("t.nodir", None, lambda: 2.5) for _ in range(3)] == [2.5] * 3
    assert _counts() == (0, 3, 0, 3)


# -- the data file of large arrays (BLOB_BYTES, the "b" form) ----------------------------------

def test_arrays_from_blob_bytes_up_go_into_the_data_file_by_offset_and_length():
    """The documented threshold (>= BLOB_BYTES = 65536 bytes), and the offsets of two arrays in
    the concatenation: the second starts where the first ends."""
    small = np.zeros(65535, dtype=np.uint8)
    first = np.arange(65536, dtype=np.uint8)             # 65536 bytes exactly
    second = np.full((2, 4096), 0.5)                     # 2 * 4096 * 8 = 65536 bytes
    blobs = []
    assert "a" in rc.encode(small, blobs) and blobs == []
    assert rc.encode(first, blobs) == {"b": [0, 65536], "dtype": "|u1", "shape": [65536]}
    assert rc.encode(second, blobs) == {"b": [65536, 65536], "dtype": "<f8", "shape": [2, 4096]}
    assert blobs == [bytes(range(256)) * 256, b"\x00\x00\x00\x00\x00\x00\xe0\x3f" * 8192]
    assert "a" in rc.encode(first)                       # without a list: inline, as before


def test_decode_reads_an_array_at_its_offset_in_the_data_file():
    blob = bytes(range(16))
    got = rc.decode({"b": [4, 8], "dtype": "<u2", "shape": [2, 2]}, blob)
    # little-endian pairs (4, 5), (6, 7), (8, 9), (10, 11): 4 + 5 * 256 = 1284, ...
    assert got.tolist() == [[1284, 1798], [2312, 2826]] and got.dtype == np.uint16
    assert got.flags.writeable and got.flags.owndata       # a copy, not a view of the file
    last = rc.decode({"b": [8, 8], "dtype": "|u1", "shape": [8]}, blob)   # ends at the file's end
    assert last.tolist() == list(range(8, 16))


@pytest.mark.parametrize("start, size", [(9, 8), (-1, 8), (-8, 8), (0, 17)])
def test_an_array_outside_the_data_file_does_not_decode(start, size):
    with pytest.raises(ValueError, match="outside the entry's data file"):
        rc.decode({"b": [start, size], "dtype": "|u1", "shape": [size]}, bytes(range(16)))


def _blob_entry(path, key, blob, payload, blob_digest=None):
    head = {"key": key, "sha256": hashlib.sha256(payload.encode()).hexdigest(),
            "blob_sha256": hashlib.sha256(blob).hexdigest() if blob_digest is None else blob_digest}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".bin").write_bytes(blob)
    path.write_text(json.dumps(head) + "\n" + payload)


def test_a_hand_built_entry_with_a_data_file_is_loaded(on, fixed_key):
    key = rc.entry_key("t.blob", None)
    path = rc.entry_path("t.blob", key)
    _blob_entry(path, key, b"\x01\x00\x02\x00", '{"b":[2,2],"dtype":"<u2","shape":[1]}')
    got = rc.cached("t.blob", None, lambda: pytest.fail("computed"))
    assert got.tolist() == [2] and _counts() == (1, 0, 0, 0)


@pytest.mark.parametrize("damage, reason", [
    ("missing", r"its data file is unreadable \(FileNotFoundError\)"),
    ("digest", "its data file's SHA-256 does not match its content"),
])
def test_a_damaged_data_file_is_rejected_with_its_reason(on, fixed_key, damage, reason):
    key = rc.entry_key("t.blob2", None)
    path = rc.entry_path("t.blob2", key)
    _blob_entry(path, key, b"\x07", '{"b":[0,1],"dtype":"|u1","shape":[1]}',
                blob_digest=hashlib.sha256(b"\x08").hexdigest() if damage == "digest" else None)
    if damage == "missing":
        path.with_suffix(".bin").unlink()
    with pytest.warns(codegen.CacheRebuildWarning, match=reason):
        assert rc.cached("t.blob2", None, lambda: 4.0) == 4.0
    assert _counts() == (0, 1, 1, 0)
    head = json.loads(path.read_text().split("\n", 1)[0])   # rewritten without a data file
    assert "blob_sha256" not in head


def test_the_data_file_on_disk_is_the_arrays_raw_bytes_and_its_digest(on, fixed_key):
    big = np.arange(8192, dtype="<i8")                   # 65536 bytes
    rc.cached("t.blob3", None, lambda: [big, 1])
    (path,) = (on / "results").glob("t.blob3_*.json")
    head, payload = path.read_text().split("\n", 1)
    raw = path.with_suffix(".bin").read_bytes()
    assert raw == b"".join(int(i).to_bytes(8, "little", signed=True) for i in range(8192))
    assert json.loads(head)["blob_sha256"] == hashlib.sha256(raw).hexdigest()
    assert json.loads(payload) == [{"b": [0, 65536], "dtype": "<i8", "shape": [8192]}, 1]


def test_a_damaged_data_file_is_replaced_by_the_recomputed_one(on):
    """The recomputed entry overwrites the old data file (``force``): the next run loads it."""
    big = np.arange(8192, dtype="<u8")                   # 65536 bytes
    rc.cached("t.blob4", None, lambda: big)
    (path,) = (on / "results").glob("t.blob4_*.json")
    data = path.with_suffix(".bin")
    data.write_bytes(b"\x00" * 65536)
    rc.reset_stats()
    with pytest.warns(codegen.CacheRebuildWarning, match="data file's SHA-256"):
        rc.cached("t.blob4", None, lambda: big)
    assert _counts() == (0, 1, 1, 0)                     # recomputed and stored again
    assert data.read_bytes() == b"".join(i.to_bytes(8, "little") for i in range(8192))
    rc.reset_stats()
    assert rc.cached("t.blob4", None, lambda: pytest.fail("computed")).tolist() == list(range(8192))
    assert _counts() == (1, 0, 0, 0)


def test_an_int_subclass_is_not_encoded_as_a_plain_int():
    """Only ``int`` itself is JSON's number: a subclass (an enum member, a flag) is refused, or
    its entry would key and decode as the plain int."""
    import enum

    class Gear(enum.IntEnum):
        LOW = 3

    class Count(int):
        pass
    for v in (Gear.LOW, Count(3)):
        with pytest.raises(TypeError, match="is not cacheable"):
            rc.encode(v)
    assert rc.encode(3) == 3 and rc.encode(True) is True


def test_the_rebuild_warning_points_at_the_callers_line(on, fixed_key):
    key = rc.entry_key("t.where", None)
    _write_entry(rc.entry_path("t.where", key), key, '[1]', digest="0" * 64)
    with pytest.warns(codegen.CacheRebuildWarning) as rec:
        rc.cached("t.where", None, lambda: [2])
    assert [w.filename for w in rec] == [__file__]


@pytest.mark.parametrize("other", ["0" * 64, "f" * 64])
def test_an_entry_of_a_key_below_or_above_is_foreign(on, fixed_key, other):
    key = rc.entry_key("t.key", 1)
    _write_entry(rc.entry_path("t.key", key), other, "[1]")
    with pytest.warns(codegen.CacheRebuildWarning, match="written for another key"):
        assert rc.cached("t.key", 1, lambda: [2]) == [2]


def test_a_cache_folder_removed_while_computing_is_made_again_for_the_entry(on):
    """The folder is made for the entry with its parents: a cache emptied by another process
    during a long computation (``rm -rf`` of the cache) still gets the result."""
    import shutil

    def compute():
        shutil.rmtree(on)
        return [7]
    assert rc.cached("t.gone", None, compute) == [7]
    assert _counts() == (0, 1, 0, 0) and len(list((on / "results").glob("t.gone_*.json"))) == 1


def test_source_files_of_a_package_tree_built_by_hand(tmp_path, monkeypatch):
    """The three package roots replaced by folders written here: every file kept under its
    package's name (data files and sub-folders too), bytecode, shared libraries and anything in
    __pycache__ left out, a root listed twice counted once, the list sorted (by hand)."""
    import gnc_sym
    from gnc_sym import derivations, models

    files = {"pkg/a.py": "1", "pkg/z.pyc": "b", "pkg/lib.so": "e", "pkg/c.so.txt": "t",
             "pkg/__pycache__/a.cpython-311.pyc": "b", "pkg/__pycache__/note.txt": "n",
             "pkg/templates/t.c": "c", "pkg/sub/b.py": "2", "mod/m.py": "3", "der/d.py": "4"}
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    (tmp_path / "pkg" / "empty").mkdir()
    monkeypatch.setattr(gnc_sym, "__path__", [str(tmp_path / "pkg"), str(tmp_path / "pkg")])
    monkeypatch.setattr(models, "__path__", [str(tmp_path / "mod")])
    monkeypatch.setattr(derivations, "__path__", [str(tmp_path / "der")])
    got = rc._source_files()
    assert got == [("gnc_sym.derivations/d.py", tmp_path / "der" / "d.py"),
                   ("gnc_sym.models/m.py", tmp_path / "mod" / "m.py"),
                   ("gnc_sym/a.py", tmp_path / "pkg" / "a.py"),
                   ("gnc_sym/c.so.txt", tmp_path / "pkg" / "c.so.txt"),
                   ("gnc_sym/sub/b.py", tmp_path / "pkg" / "sub" / "b.py"),
                   ("gnc_sym/templates/t.c", tmp_path / "pkg" / "templates" / "t.c")]


def test_a_large_array_without_a_blob_list_is_encoded_inline(fixed_key):
    """encode without ``blobs`` (a key's inputs) writes even an array of BLOB_BYTES or more
    inline as base64, so a large input array is keyed by its bytes."""
    a = np.arange(rc.BLOB_BYTES // 8, dtype="<f8")
    enc = rc.encode(a)
    assert set(enc) == {"a", "dtype", "shape"} and base64.b64decode(enc["a"]) == a.tobytes()
    b = a.copy()
    b[-1] = -1.0
    assert rc.entry_key("k.big", a) != rc.entry_key("k.big", b)
    assert rc.entry_key("k.big", a) == rc.entry_key("k.big", a.copy())


def test_numpy_scalars_of_other_bytes_are_not_the_same_in_either_order():
    """2.0 and 1.0 as float64: the little-endian bytes of 1.0 (…f0 3f) sort above those of 2.0
    (…00 40), so an order test in place of equality passes one of the two orders."""
    for a, b in ((np.float64(1), np.float64(2)), (np.int32(1), np.int32(256))):
        assert not rc._same(a, b) and not rc._same(b, a)
    assert rc._same(np.float64(2), np.float64(2.0))


def test_a_longer_sequence_is_not_the_same_as_its_prefix_in_either_order():
    """zip stops at the shorter one: only the length tells [1, 2, 3] from [1, 2], each way."""
    assert not rc._same([1, 2, 3], [1, 2]) and not rc._same([1, 2], [1, 2, 3])
    assert not rc._same((1, 2, 3), (1, 2)) and not rc._same((1, 2), (1, 2, 3))
    assert not rc._same([0.5], []) and rc._same((0.5, 1), (0.5, 1))


def test_sympy_values_equal_by_sympy_but_written_otherwise_are_not_the_same():
    """Symbol('x', commutative=True) == Symbol('x') in SymPy, but their srepr differ (the
    explicit assumption is written out): not the same value, in either order."""
    a, b = sp.Symbol("x", commutative=True), sp.Symbol("x")
    assert a == b and sp.srepr(a) != sp.srepr(b)          # the premise, by SymPy itself
    assert not rc._same(a, b) and not rc._same(b, a)
    assert rc._same(a, sp.Symbol("x", commutative=True))


def test_source_files_of_an_install_without_a_sub_package(tmp_path, monkeypatch):
    """gnc_sym.models cannot be imported (an install without it: None in sys.modules makes the
    import raise ImportError): its files are simply not part of the digest, the others are."""
    import sys

    import gnc_sym
    from gnc_sym import derivations

    for rel in ("pkg/a.py", "der/d.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x")
    monkeypatch.setattr(gnc_sym, "__path__", [str(tmp_path / "pkg")])
    monkeypatch.setattr(derivations, "__path__", [str(tmp_path / "der")])
    monkeypatch.setitem(sys.modules, "gnc_sym.models", None)
    assert rc._source_files() == [("gnc_sym.derivations/d.py", tmp_path / "der" / "d.py"),
                                  ("gnc_sym/a.py", tmp_path / "pkg" / "a.py")]
