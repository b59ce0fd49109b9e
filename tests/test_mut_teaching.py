"""gnc_sym.teaching, the grader's decisions (issue 24, mutation score).

A wrong answer graded right, or a right one graded wrong, is the failure each test guards: the
tolerance |g − k| <= atol + rtol |k| at exactly representable numbers, matrices and vectors
entry by entry (1-based positions named), expressions by equivalence with a counterexample
checked by hand, choices, sets, the points of a question and of a grade, and the seeded draws
(their grid, rounding and clamping worked by hand, and numpy's generator re-run in the test).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gnc_sym import teaching
from gnc_sym.errors import DesignError, ParameterError


def key(answers, points=None, params=None, variant=7):
    return {"variant": variant, "params": params or {}, "answers": answers,
            "points": points or {q: 3 for q in answers}, "steps": {}}


# ------------------------------------------------------------------------------------------------
# numbers
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("k", [8.0, -8.0])
def test_number_tolerance_boundary_is_inclusive_and_relative_to_the_key(k):
    K = key({"q": {"v": k}})
    # rtol 0.25, atol 0.5: |g - k| <= 0.5 + 0.25 * 8 = 2.5 (dyadic: exact)
    for g in (k + 2.5, k - 2.5):
        r = teaching.check("q", {"v": g}, K, rtol=0.25, atol=0.5)
        assert (r["verdict"], r["points"]) == ("correct", 3), g
    for g in (k + 2.625, k - 2.625):
        r = teaching.check("q", {"v": g}, K, rtol=0.25, atol=0.5)
        assert (r["verdict"], r["points"]) == ("wrong", 0), g
        assert "is not within 25% of the expected value" in r["feedback"]
    # relative to the key's value, not the answer's: k = 8, g = 10.5 is 2.5 off (in), and
    # g = 10.625 is out although 0.25 * 10.625 + 0.5 > 2.625
    assert teaching.check("q", {"v": abs(k) + 2.625}, key({"q": {"v": abs(k)}}), rtol=0.25,
                          atol=0.5)["points"] == 0


def test_number_default_tolerance_is_two_percent_plus_1e_6():
    K = key({"q": {"v": 100.0}, "z": {"v": 0.0}})
    assert teaching.check("q", {"v": 102.0}, K)["points"] == 3
    assert teaching.check("q", {"v": 98.0}, K)["points"] == 3
    assert teaching.check("q", {"v": 102.01}, K)["points"] == 0
    assert teaching.check("q", {"v": 97.99}, K)["points"] == 0
    assert teaching.check("z", {"v": 1e-6}, K)["points"] == 3
    assert teaching.check("z", {"v": -1e-6}, K)["points"] == 3
    assert teaching.check("z", {"v": 1.1e-6}, K)["points"] == 0
    assert teaching.RTOL == 0.02 and teaching.ATOL == 1e-6


def test_number_answers_of_the_wrong_kind_score_nothing():
    K = key({"q": {"v": 1.5}})
    assert teaching.check("q", {"v": "1.5"}, K)["points"] == 3          # a number as text
    assert teaching.check("q", {"v": np.float64(1.5)}, K)["points"] == 3
    assert teaching.check("q", {"v": 1}, key({"q": {"v": 1}}))["verdict"] == "correct"
    for bad, needle in [(True, "must be a number (got bool)"), ("abc", "got 'abc'"),
                        ([1.5], "got list"), (float("nan"), "finite"), ("inf", "finite"),
                        (None, "missing: v")]:
        r = teaching.check("q", {"v": bad}, K)
        assert r["points"] == 0 and needle in r["feedback"], (bad, r)
    r = teaching.check("q", {"v": 1.5}, K)
    assert r["feedback"] == "v: correct (1.5)"


# ------------------------------------------------------------------------------------------------
# matrices and vectors
# ------------------------------------------------------------------------------------------------

MAT = key({"m": {"A": [[0.0, 10.0], [2.0, -0.5]]}, "v": {"b": [0.0, 0.25, 4.0]}},
          params={"U": 10.0, "T": 2.0, "flag": True, "bad": float("nan"), "name": "x"})


def test_matrix_entries_named_row_and_column_1_based():
    assert teaching.check("m", {"A": [[0, 10], [2, -0.5]]}, MAT)["points"] == 3
    assert teaching.check("m", {"A": "[[0, U], [T, -1/T]]"}, MAT)["points"] == 3
    assert teaching.check("m", {"A": "[0, U; T, -1/T]"}, MAT)["points"] == 3
    r = teaching.check("m", {"A": "[[0, U], [-T, -1/T]]"}, MAT)
    assert r["points"] == 0
    assert r["feedback"] == "A: entry (row 2, column 1) is -2, expected 2"
    r = teaching.check("m", {"A": [[0, 10], [2, 0.5]]}, MAT)
    assert r["feedback"] == "A: entry (row 2, column 2) is 0.5, expected -0.5"
    # within 2 %: 10.19 for 10 (and a zero entry within atol)
    assert teaching.check("m", {"A": [[1e-7, 10.19], [2, -0.5]]}, MAT)["points"] == 3
    assert teaching.check("m", {"A": [[0, 10.21], [2, -0.5]]}, MAT)["points"] == 0
    r = teaching.check("m", {"A": [[0, 10], [2, -0.5]]}, MAT, rtol=0.0, atol=0.0)
    assert r["points"] == 3
    r = teaching.check("m", {"A": [[1, 10], [2, -0.5], [0, 0]]}, MAT)
    assert r["feedback"] == "A: must be 2x2 (got 3x2)"
    r = teaching.check("m", {"A": "[[0, V], [2, -0.5]]"}, MAT)
    assert r["points"] == 0 and "unknown symbol 'V'" in r["feedback"]


def test_matrix_feedback_lists_four_wrong_entries_and_counts_the_rest():
    K = key({"m": {"A": [[1.0] * 3] * 2}})
    r = teaching.check("m", {"A": [[2] * 3] * 2}, K)
    assert r["feedback"].count("is 2, expected 1") == 4 and r["feedback"].endswith(
        "(and 2 more)")
    r = teaching.check("m", {"A": [[2, 2, 1], [2, 2, 1]]}, K)
    assert r["feedback"].count("is 2, expected 1") == 4 and "more" not in r["feedback"]


def test_vectors_as_column_or_row_and_their_entries():
    assert teaching.check("v", {"b": [0, 0.25, 4]}, MAT)["points"] == 3
    assert teaching.check("v", {"b": "[0; 1/(2*T); 2*T]"}, MAT)["points"] == 3
    assert teaching.check("v", {"b": [[0, 0.25, 4]]}, MAT)["points"] == 3      # a row: transposed
    assert teaching.check("v", {"b": [[0], [0.25], [4]]}, MAT)["points"] == 3
    r = teaching.check("v", {"b": [0, 0.25, -4]}, MAT)
    assert r["points"] == 0 and r["feedback"] == "b: entry 3 is -4, expected 4"
    r = teaching.check("v", {"b": [0, 0.25]}, MAT)
    assert r["feedback"] == "b: must be a vector of 3 entries (got 2x1)"
    # a one-entry vector written as a 1x1 is that entry
    one = key({"s": {"c": [2.0]}})
    assert teaching.check("s", {"c": [2]}, one)["points"] == 3
    assert teaching.check("s", {"c": "[[3]]"}, one)["feedback"] == "c: entry 1 is 3, expected 2"


# ------------------------------------------------------------------------------------------------
# expressions
# ------------------------------------------------------------------------------------------------

def test_expression_equivalent_forms_and_a_counterexample_worked_by_hand():
    K = key({"e": {"f": "K/T*(1 - exp(-t/T))"}}, params={"K": 0.5, "T": 4.0})
    for ok in ("K/T - K/T*exp(-t/T)", "(K - K*exp(-t/T))/T", "K*(1-exp(-t/T))/T"):
        r = teaching.check("e", {"f": ok}, K)
        assert (r["verdict"], r["points"]) == ("correct", 3), ok
    r = teaching.check("e", {"f": "K*T*(1 - exp(-t/T))"}, K)
    assert r["points"] == 0 and "is not equivalent to the expected expression" in r["feedback"]
    pt = dict(kv.split(" = ") for kv in r["feedback"].split("; at ")[1].split(" it is")[0]
              .split(", "))
    Kv, Tv, tv = float(pt["K"]), float(pt["T"]), float(pt["t"])
    got = float(r["feedback"].split(" it is ")[1].split(",")[0])
    want = float(r["feedback"].split("the expected one is ")[1])
    assert got == pytest.approx(Kv * Tv * (1 - math.exp(-tv / Tv)), rel=1e-5)
    assert want == pytest.approx(Kv / Tv * (1 - math.exp(-tv / Tv)), rel=1e-5)
    assert Tv > 0 and Kv > 0    # the variant's positive parameters are positive symbols


def test_expression_positive_parameters_decide_equivalence():
    # sqrt(U^2) = U only for U > 0: U is positive in this variant, and real (either sign) when
    # the variant gives it a negative value or does not give it
    pos = key({"e": {"f": "U"}}, params={"U": 3.0})
    assert teaching.check("e", {"f": "sqrt(U^2)"}, pos)["points"] == 3
    assert teaching.check("e", {"f": "abs(U)"}, pos)["points"] == 3
    neg = key({"e": {"f": "U"}}, params={"U": -3.0})
    assert teaching.check("e", {"f": "sqrt(U^2)"}, neg)["points"] == 0
    free = key({"e": {"f": "U"}})
    assert teaching.check("e", {"f": "abs(U)"}, free)["points"] == 0
    # any positive value makes a positive symbol, also one below 1 (a time constant of 0.5 s)
    small = key({"e": {"f": "T"}}, params={"T": 0.5})
    assert teaching.check("e", {"f": "sqrt(T^2)"}, small)["points"] == 3
    zero = key({"e": {"f": "T"}}, params={"T": 0.0})
    assert teaching.check("e", {"f": "sqrt(T^2)"}, zero)["points"] == 0


def test_expression_key_that_is_a_number_and_answers_that_are_numbers():
    K = key({"e": {"f": "2*pi/4"}, "s": {"f": "U*psi"}})
    assert teaching.check("e", {"f": math.pi / 2}, K)["points"] == 3
    assert teaching.check("e", {"f": "pi/2"}, K)["points"] == 3
    assert teaching.check("e", {"f": 1.02 * math.pi / 2}, K)["points"] == 3     # within 2 %
    assert teaching.check("e", {"f": 1.03 * math.pi / 2}, K)["points"] == 0
    r = teaching.check("s", {"f": 3.0}, K)
    assert r["points"] == 0 and "must be an expression in the symbols U, psi" in r["feedback"]
    for bad in (True, [1], {"a": 1}):
        r = teaching.check("s", {"f": bad}, K)
        assert r["points"] == 0 and "must be an expression" in r["feedback"]
    r = teaching.check("s", {"f": "U*"}, K)
    assert r["points"] == 0 and "cannot be parsed" in r["feedback"]
    assert teaching.check("s", {"f": "psi*U"}, K)["feedback"] == "f: correct (identical)"


# ------------------------------------------------------------------------------------------------
# choices and sets
# ------------------------------------------------------------------------------------------------

def test_choices_yes_no_and_booleans():
    K = key({"y": {"a": "YES"}, "n": {"a": "no"}, "t": {"a": True}, "f": {"a": False}})
    for q, right, wrong in [("y", ["yes", " Y ", True, "true", "YES"], ["no", False, "n"]),
                            ("n", ["NO", "n", False, "false"], ["yes", True]),
                            ("t", ["yes", True, "y"], ["no", False]),
                            ("f", ["no", False, "FALSE"], ["yes", True])]:
        for g in right:
            r = teaching.check(q, {"a": g}, K)
            assert r["points"] == 3 and r["feedback"].startswith("a: correct"), (q, g)
        for g in wrong:
            r = teaching.check(q, {"a": g}, K)
            assert r["points"] == 0 and r["feedback"].endswith("is not the answer"), (q, g)
    for g in ("maybe", 1, 0, None):
        assert teaching.check("y", {"a": g}, K)["points"] == 0


def test_sets_order_free_missing_and_extra_named():
    K = key({"s": {"x": ["h", "u", "w"]}})
    assert teaching.check("s", {"x": ["w", "h", "u"]}, K)["points"] == 3
    assert teaching.check("s", {"x": "w, h;u"}, K)["points"] == 3
    assert teaching.check("s", {"x": ["w", "h", "u", "u"]}, K)["points"] == 3
    r = teaching.check("s", {"x": ["h", "u"]}, K)
    assert (r["points"], r["feedback"]) == (0, "x: missing w")
    r = teaching.check("s", {"x": ["h", "u", "w", "q", "a"]}, K)
    assert (r["points"], r["feedback"]) == (0, "x: not needed: a, q")
    r = teaching.check("s", {"x": ["h", "q"]}, K)
    assert r["feedback"] == "x: missing u, w; not needed: q"
    for bad in ([1, 2], 3, ["h", 2]):
        assert teaching.check("s", {"x": bad}, K)["feedback"] == "x: must be a list of names"


# ------------------------------------------------------------------------------------------------
# a question, a grade
# ------------------------------------------------------------------------------------------------

Q = key({"one": {"v": 2.0}, "two": {"a": 1.0, "b": "YES"}}, points={"one": 2, "two": 5})


def test_every_field_must_be_right_for_the_points():
    r = teaching.check("two", {"a": 1.0, "b": "yes"}, Q)
    assert r == {"question": "two", "points": 5, "max_points": 5, "verdict": "correct",
                 "feedback": "a: correct (1); b: correct (YES)"}
    for ans in ({"a": 1.0, "b": "no"}, {"a": 3.0, "b": "yes"}, {"a": 1.0}, {"b": "yes"},
                {"a": 1.0, "b": None}):
        r = teaching.check("two", ans, Q)
        assert (r["points"], r["verdict"]) == (0, "wrong"), ans
    r = teaching.check("two", {"a": 1.0}, Q)
    assert r["feedback"] == "a: correct (1); missing: b"
    r = teaching.check("two", {"c": 1}, Q)
    assert r["verdict"] == "missing" and r["points"] == 0
    assert r["feedback"] == "not asked (ignored): c; missing: a, b"
    r = teaching.check("two", {"a": 1.0, "b": "yes", "z": 0, "c": 1}, Q)
    assert r["points"] == 5 and r["feedback"].endswith("not asked (ignored): c, z")


def test_bare_values_missing_answers_and_unknown_questions():
    assert teaching.check("one", 2.0, Q)["points"] == 2
    assert teaching.check("one", 2.5, Q)["points"] == 0
    r = teaching.check("two", 1.0, Q)
    assert r["verdict"] == "invalid" and r["points"] == 0 and "fields a, b" in r["feedback"]
    for none in (None, {}, ""):
        r = teaching.check("one", none, Q)
        assert (r["verdict"], r["points"], r["max_points"]) == ("missing", 0, 2)
    with pytest.raises(ParameterError, match="'question'.*not in the key .questions: one, two.*'three'"):
        teaching.check("three", 1, Q)
    # a question without points in the key is worth 0
    K = {**Q, "points": {"one": 2}}
    assert teaching.check("two", {"a": 1.0, "b": "yes"}, K)["points"] == 0


def test_grade_sums_the_points_in_the_keys_order():
    g = teaching.grade(Q, {"answers": {"two": {"a": 1.0, "b": True}}})
    assert (g["variant"], g["score"], g["max_score"]) == (7, 5, 7)
    assert [q["question"] for q in g["questions"]] == ["one", "two"]
    assert [q["verdict"] for q in g["questions"]] == ["missing", "correct"]
    g = teaching.grade(Q, {"answers": {"one": 2.01, "two": {"a": 1.0, "b": True}}, "variant": 7})
    assert g["score"] == 7
    g = teaching.grade(Q, {"answers": {"one": 2.1, "two": {"a": 1.01, "b": True}}})
    assert g["score"] == 5
    g = teaching.grade(Q, {"answers": {"one": 2.0, "two": {"a": 1.0, "b": False}}})
    assert g["score"] == 2
    g = teaching.grade(Q, {"answers": {}}, rtol=0.1)
    assert g["score"] == 0
    g = teaching.grade(Q, {"answers": {"one": 2.1}}, rtol=0.1)
    assert g["score"] == 2
    g = teaching.grade(Q, {"answers": {"one": 2.1}}, rtol=0.0, atol=0.2)
    assert g["score"] == 2


def test_a_field_the_checkers_cannot_handle_is_feedback():
    # an answer field whose key value is of an unsupported type cannot come from a valid key;
    # a bad given value in a matrix (a dict) is feedback, not an exception
    r = teaching.check("m", {"A": {"x": 1}}, MAT)
    assert r["points"] == 0 and r["feedback"].startswith("A: ")
    r = teaching.check("m", {"A": "[[1/0, 0], [0, 0]]"}, MAT)
    assert r["points"] == 0 and "divides by zero" in r["feedback"]


# ------------------------------------------------------------------------------------------------
# the key and answers files
# ------------------------------------------------------------------------------------------------

def test_validate_key_names_the_field():
    good = key({"q": {"v": 1.0}})
    assert teaching.validate_key(good) is good
    for name in ("variant", "params", "answers", "points", "steps"):
        bad = {k: v for k, v in good.items() if k != name}
        with pytest.raises(ParameterError, match=f"has no '{name}'"):
            teaching.validate_key(bad)
    for name, value, needle in [("variant", "1", "an integer"), ("variant", True, "an integer"),
                                ("params", [], "an object"), ("steps", None, "an object")]:
        with pytest.raises(ParameterError, match=f"key {name}.*{needle}"):
            teaching.validate_key({**good, name: value})
    with pytest.raises(ParameterError, match="key answers q"):
        teaching.validate_key({**good, "answers": {"q": {}}})
    with pytest.raises(ParameterError, match="key answers q"):
        teaching.validate_key({**good, "answers": {"q": 1.0}})
    with pytest.raises(ParameterError, match="key points q"):
        teaching.validate_key({**good, "points": {}})
    with pytest.raises(ParameterError, match="key points q"):
        teaching.validate_key({**good, "points": {"q": True}})
    with pytest.raises(ParameterError, match="unsupported type dict"):
        teaching.validate_key({**good, "answers": {"q": {"v": {"a": 1}}}})
    with pytest.raises(ParameterError, match="must be a JSON object"):
        teaching.validate_key([good])


def test_load_key_and_answers_files(tmp_path):
    k = key({"q": {"v": 1.0}})
    (tmp_path / "key.json").write_text(json.dumps(k))
    assert teaching.load_key(tmp_path / "key.json") == k
    (tmp_path / "a.json").write_text(json.dumps({"answers": {"q": {"v": 1}}}))
    assert teaching.load_answers(tmp_path / "a.json", k) == {"answers": {"q": {"v": 1}}}
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ParameterError, match="'key'.*not valid JSON"):
        teaching.load_key(tmp_path / "bad.json")
    with pytest.raises(ParameterError, match="'answers'.*does not exist"):
        teaching.load_answers(tmp_path / "none.json", k)
    with pytest.raises(ParameterError, match="'key'.*not a folder"):
        teaching.load_key(tmp_path)
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ParameterError, match="not valid JSON"):
        teaching.load_key(tmp_path / "bin.json")
    assert teaching.validate_answers({"answers": {}, "variant": 7}, k)
    assert teaching.validate_answers({"answers": {}, "variant": None}, k)
    with pytest.raises(ParameterError, match="variant 7.*variant 0"):
        teaching.validate_answers({"answers": {}, "variant": 0}, k)
    with pytest.raises(ParameterError, match="must be a JSON object"):
        teaching.validate_answers({"answers": [1]}, k)


# ------------------------------------------------------------------------------------------------
# drawing variants
# ------------------------------------------------------------------------------------------------

def test_round_sig_by_hand():
    assert teaching.round_sig(0.012345, 2) == 0.012
    assert teaching.round_sig(98765.0, 3) == 98800.0
    assert teaching.round_sig(-2.46, 2) == -2.5
    assert teaching.round_sig(7.0, 1) == 7.0
    assert teaching.round_sig(0.0, 3) == 0.0
    assert math.isinf(teaching.round_sig(math.inf, 2))
    assert math.isnan(teaching.round_sig(math.nan, 2))


def test_draws_on_a_step_grid_match_numpy_by_hand():
    spec = {"a": {"range": (10, 20), "step": 2.5}, "b": {"range": (1, 3), "digits": 2}}
    p, refused = teaching.draw_parameters(spec, 4)
    assert refused == 0
    rng = np.random.default_rng([4])
    a = 10 + 2.5 * int(rng.integers(0, 5))          # grid 10, 12.5, 15, 17.5, 20 (5 points)
    b = float(f"{rng.uniform(1, 3):.1e}")
    assert p == {"a": a, "b": b}
    seen = {teaching.draw_parameters({"a": spec["a"]}, s)[0]["a"] for s in range(60)}
    assert seen == {10.0, 12.5, 15.0, 17.5, 20.0}
    # a step that does not divide the range: 0, 0.3, 0.6, 0.9 (never above 1)
    seen = {teaching.draw_parameters({"a": {"range": (0, 1), "step": 0.3}}, s)[0]["a"]
            for s in range(60)}
    assert seen == {0.0, 0.3, 0.6, 0.9}
    # a negative-zero grid point prints as 0
    v = teaching.draw_parameters({"a": {"range": (-0.0, 0.0), "step": 1}}, 0)[0]["a"]
    assert math.copysign(1, v) == 1.0


def test_draws_are_rounded_inside_the_range():
    # uniform on [0.96, 1.04] rounded to 1 significant digit is 1.0 always; rounded draws are
    # clamped into [lo, hi]
    vals = {teaching.draw_parameters({"a": {"range": (0.96, 1.04), "digits": 1}}, s)[0]["a"]
            for s in range(20)}
    assert vals == {1.0}
    vals = [teaching.draw_parameters({"a": {"range": (1.2, 1.24), "digits": 1}}, s)[0]["a"]
            for s in range(20)]
    assert set(vals) == {1.2}
    vals = [teaching.draw_parameters({"a": {"range": (0.951, 0.99), "digits": 1}}, s)[0]["a"]
            for s in range(20)]
    assert set(vals) == {0.99}           # 1.0 rounded, clamped down to hi
    vals = [teaching.draw_parameters({"a": {"range": (1.01, 1.04), "digits": 1}}, s)[0]["a"]
            for s in range(20)]
    assert set(vals) == {1.01}           # 1.0 rounded, clamped up to lo
    # the default is 2 significant digits
    p, _ = teaching.draw_parameters({"a": {"range": (1, 9)}}, 2)
    assert p["a"] == float(f"{np.random.default_rng([2]).uniform(1, 9):.1e}")


def test_seed_forms_and_refusals():
    spec = {"a": {"range": (0, 1), "digits": 6}}
    assert teaching.draw_parameters(spec, [3, 1]) == teaching.draw_parameters(spec, (3, 1))
    assert teaching.draw_parameters(spec, [3, 1]) != teaching.draw_parameters(spec, [3, 2])
    assert teaching.draw_parameters(spec, np.int64(5)) == teaching.draw_parameters(spec, 5)
    assert teaching.draw_parameters(spec, 0)[0]["a"] == float(
        f"{np.random.default_rng([0]).uniform(0, 1):.5e}")
    g = np.random.default_rng(9)
    p1, _ = teaching.draw_parameters(spec, g)
    p2, _ = teaching.draw_parameters(spec, g)                  # the same generator goes on
    assert p1 != p2 and p1 == teaching.draw_parameters(spec, np.random.default_rng(9))[0]
    for bad in (-1, [1, -1], [], True, 1.5, "3", [1, True]):
        with pytest.raises(ParameterError, match="'variant'.*non-negative integer"):
            teaching.draw_parameters(spec, bad)


def test_refused_draws_are_redrawn_from_the_same_generator_until_max_draws():
    spec = {"a": {"range": (0, 1), "digits": 6}}
    rng = np.random.default_rng([1])
    firsts = [float(f"{rng.uniform(0, 1):.5e}") for _ in range(4)]
    seen = []

    def accept(p):
        seen.append(p["a"])
        if p["a"] != firsts[3]:
            raise DesignError("not this one")
    p, refused = teaching.draw_parameters(spec, 1, accept)
    assert seen == firsts and p == {"a": firsts[3]} and refused == 3

    def never(p):
        raise ParameterError("a", f"refused {p['a']}")
    with pytest.raises(DesignError, match=r"variant 1: no well-posed draw in 5 tries \(last: "):
        teaching.draw_parameters(spec, 1, never, max_draws=5)
    calls = []
    with pytest.raises(DesignError):
        teaching.draw_parameters(spec, 1, lambda p: calls.append(1) or never(p), max_draws=5)
    assert len(calls) == 5

    def other(p):
        raise ValueError("a bug, not a refusal")
    with pytest.raises(ValueError):
        teaching.draw_parameters(spec, 1, other)


def test_a_wrong_shape_names_the_keys_rows_and_columns():
    K = key({"m": {"A": [[1.0, 0.0, 2.0], [0.0, 1.0, 3.0]]}})
    r = teaching.check("m", {"A": [[1, 0], [0, 1]]}, K)
    assert (r["points"], r["feedback"]) == (0, "A: must be 2x3 (got 2x2)")
    r = teaching.check("m", {"A": [[1, 0, 2], [0, 1, 3]]}, K)
    assert r["points"] == 3
    r = teaching.check("m", {"A": [[1, 0], [0, 1], [2, 3]]}, K)      # the transpose: refused
    assert (r["points"], r["feedback"]) == (0, "A: must be 2x3 (got 3x2)")


def test_an_answer_undefined_almost_everywhere_scores_nothing():
    """U psi / (|sign psi| - 1) is a division by zero for every psi != 0 and 0 at psi = 0, where
    U psi is 0 too: it was graded correct from that one point."""
    K = key({"e": {"f": "U*psi"}}, params={"U": 10.0})
    for wrong in ("U*psi/(abs(sign(psi)) - 1)", "-U*psi/(abs(sign(psi)) - 1)"):
        r = teaching.check("e", {"f": wrong}, K)
        assert (r["verdict"], r["points"]) == ("wrong", 0), wrong
        assert "is not equivalent to the expected expression" in r["feedback"]
    r = teaching.check("e", {"f": "U*psi*abs(sign(psi - 1))/sign(psi - 1)^2"}, K)
    assert (r["verdict"], r["points"]) == ("correct", 3)
