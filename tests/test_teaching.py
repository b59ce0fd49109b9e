"""Exam variants, the key and the grader (issue 20).

Expected values come from closed forms worked by hand (turning radius, PD gains, error dynamics,
INS gains), scipy's Riccati solver and ``gnc-sym solve --set`` run in a separate process on the
variant's numbers; the grader is checked on typical student mistakes, each of which must cost
exactly its sub-question's points.

The 200-seed check (seeds 0-199: every draw well-posed, no two identical) draws the numbers and
runs the refusals of ``solve`` (:func:`exam_variant.well_posed`) for each seed; the full solve of
every sub-question is run for one seed with all problems and two seeds with Problem 1 only
(solving all four problems takes about a minute per variant on the 2-core machine).
"""
import copy
import json
import math
import os
import subprocess
import tempfile
import sys

import numpy as np
import pytest
import scipy.linalg

from gnc_sym import teaching
from gnc_sym.cli import main
from gnc_sym.derivations import exam_variant as ev
from gnc_sym.errors import ParameterError

SEED = 3


# `python -c` puts the working folder first on sys.path: run outside the checkout, or its gnc_sym/
# (without the mapped models/ and derivations/) shadows the installed package
OUTSIDE = tempfile.gettempdir()


def cli(capsys, *args):
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------------------------------------
# the engine on a small key written by hand
# ------------------------------------------------------------------------------------------------

HAND_KEY = {"variant": 1, "params": {"U": 10.0, "T": 22.0, "K": 0.1},
            "answers": {"1a": {"turning_radius": 572.957795}, "1b": {"y_e_dot": "U*psi"},
                        "1c": {"A": [[0, 10, 0], [0, 0, 1], [0, 0, -1 / 22]],
                               "b": [0, 0, 0.1 / 22]},
                        "2e": {"signals": ["h", "u", "w"]}, "4a": {"answer": "YES"}},
            "points": {"1a": 2, "1b": 2, "1c": 5, "2e": 3, "4a": 2}, "steps": {}}


def test_number_within_the_stated_tolerance():
    assert teaching.check("1a", {"turning_radius": 573.0 * 1.019}, HAND_KEY)["points"] == 2
    r = teaching.check("1a", {"turning_radius": 573.0 * 1.03}, HAND_KEY)
    assert r["points"] == 0 and r["verdict"] == "wrong" and "2%" in r["feedback"]


def test_matrix_entry_named_and_symbolic_entries_take_the_variant_numbers():
    r = teaching.check("1c", {"A": "[[0, U, 0], [0, 0, 1], [0, 0, -1/T]]", "b": "[0, 0, K/T]"},
                       HAND_KEY)
    assert r["verdict"] == "correct" and r["points"] == 5
    r = teaching.check("1c", {"A": [[0, -10, 0], [0, 0, 1], [0, 0, -1 / 22]], "b": [0, 0, 0.1 / 22]},
                       HAND_KEY)
    assert r["points"] == 0 and "A: entry (row 1, column 2) is -10, expected 10" in r["feedback"]
    assert "b: correct" in r["feedback"]


def test_expression_equivalence_and_counterexample():
    assert teaching.check("1b", {"y_e_dot": "psi*U"}, HAND_KEY)["points"] == 2
    r = teaching.check("1b", {"y_e_dot": "U*sin(psi)"}, HAND_KEY)
    assert r["points"] == 0
    # the counterexample is a point where the two differ: check it independently
    fb = r["feedback"]
    assert "at U = " in fb and "psi = " in fb
    pt = dict(kv.split(" = ") for kv in fb.split("at ")[1].split(" it is")[0].split(", "))
    U, psi = float(pt["U"]), float(pt["psi"])
    assert U > 0 and abs(U * math.sin(psi) - U * psi) > 1e-6


def test_missing_and_wrong_shaped_answers_are_feedback_not_errors():
    assert teaching.check("1a", None, HAND_KEY) == {
        "question": "1a", "points": 0, "max_points": 2, "verdict": "missing",
        "feedback": "no answer (0 points)"}
    r = teaching.check("1c", {"A": [[0, 10], [0, 0]], "b": "[[0, 0, K/T"}, HAND_KEY)
    assert r["points"] == 0 and "must be 3x3 (got 2x2)" in r["feedback"]
    assert "b: " in r["feedback"] and "cannot be parsed" in r["feedback"]
    for bad in ({"A": {"x": 1}}, {"A": "[[0, foo]]"}, {"A": True}, [1, 2], "rubbish"):
        r = teaching.check("1c", bad, HAND_KEY)
        assert r["points"] == 0 and r["verdict"] in ("wrong", "invalid", "missing")
    r = teaching.check("1c", {"A": HAND_KEY["answers"]["1c"]["A"]}, HAND_KEY)
    assert r["points"] == 0 and "missing: b" in r["feedback"]


def test_printed_rounded_pd_gains_are_accepted():
    # ERRATA 9: at the exam's numbers the exact gains are Kp = 19.8 (1 + sqrt 2) = 47.8014 and
    # Kd = 132/sqrt(sqrt 2 - 1) - 10 = 195.098; the printed 48.6 and 196.8 (from omega_n rounded
    # to 0.47) are within the stated 2 %, the printed zeta = 0.1 design (Kd = -1.44) is not
    key = {"variant": 0, "params": {}, "points": {"1f": 5}, "steps": {},
           "answers": {"1f": {"Kp": 19.8 * (1 + math.sqrt(2)),
                              "Kd": 132 / math.sqrt(math.sqrt(2) - 1) - 10}}}
    assert teaching.check("1f", {"Kp": 48.6, "Kd": 196.8}, key)["points"] == 5
    r = teaching.check("1f", {"Kp": 8.32, "Kd": -1.44}, key)
    assert r["points"] == 0 and "Kp: 8.32" in r["feedback"] and "Kd: -1.44" in r["feedback"]


def test_sets_and_choices():
    assert teaching.check("2e", {"signals": ["w", "h", "u"]}, HAND_KEY)["points"] == 3
    r = teaching.check("2e", {"signals": ["h", "u", "q"]}, HAND_KEY)
    assert r["points"] == 0 and "missing w" in r["feedback"] and "not needed: q" in r["feedback"]
    assert teaching.check("4a", "yes", HAND_KEY)["points"] == 2
    assert teaching.check("4a", {"answer": "NO"}, HAND_KEY)["points"] == 0
    assert teaching.check("4a", {"answer": "maybe"}, HAND_KEY)["points"] == 0


def test_answers_file_shape_and_variant_are_checked():
    with pytest.raises(ParameterError, match="answers"):
        teaching.validate_answers([1, 2], HAND_KEY)
    with pytest.raises(ParameterError, match="'9z' is not in the key"):
        teaching.validate_answers({"answers": {"9z": 1}}, HAND_KEY)
    with pytest.raises(ParameterError, match="variant 1.*variant 2"):
        teaching.validate_answers({"variant": 2, "answers": {}}, HAND_KEY)
    with pytest.raises(ParameterError, match="key"):
        teaching.validate_key({"variant": 1, "answers": {}})


def test_draw_parameters_redraws_refused_draws():
    calls = []

    def accept(p):
        calls.append(p)
        if len(calls) < 3:
            raise ParameterError("x", "refused")
    p, refused = teaching.draw_parameters({"x": {"range": (1, 2), "digits": 2}}, 5, accept)
    assert refused == 2 and p == calls[-1] and 1 <= p["x"] <= 2
    with pytest.raises(ParameterError, match="variant"):
        teaching.draw_parameters({}, -1)


# ------------------------------------------------------------------------------------------------
# variants: 200 seeds cheaply, one seed fully
# ------------------------------------------------------------------------------------------------

def test_200_variants_are_well_posed_and_distinct(monkeypatch):
    accepted = {}
    check = ev.well_posed

    def spy(n, p):   # the refusals of solve, recording the draws they accept
        check(n, p)
        accepted[n] = dict(p)
    monkeypatch.setattr(ev, "well_posed", spy)
    seen = set()
    for seed in range(200):
        accepted.clear()
        d = ev.draw(seed)
        for n, p in d.items():
            assert accepted[n] == p, (seed, n)    # the draw returned is one the checks accepted
            for name, spec in ev.RANGES[n].items():
                lo, hi = spec["range"]
                assert lo <= p[name] <= hi, (seed, name)
        seen.add(json.dumps(d, sort_keys=True))
    assert len(seen) == 200


def test_seed_and_problem_refusals():
    for bad in ("x", "1.5", "-3", ""):
        with pytest.raises(ParameterError, match="variant"):
            ev.check_seed(bad)
    with pytest.raises(ParameterError, match="unknown problem '5'"):
        ev.check_problems("1,5")
    # a problem's numbers do not depend on which other problems are drawn
    assert ev.draw(11, "1") == {"1": ev.draw(11)["1"]}


@pytest.fixture(scope="module")
def variant(tmp_path_factory):
    out = tmp_path_factory.mktemp("variant") / "exam"
    res = ev.write_variant(SEED, str(out))
    key = json.loads((out / "key.json").read_text())
    return res, key, out


def test_exam_files_and_contract(variant):
    res, key, out = variant
    assert set(res) == {"variant", "problems", "params", "files"}
    assert res["variant"] == SEED and res["problems"] == ["1", "2", "3", "4"]
    assert sorted(os.path.basename(f) for f in res["files"]) == [
        "answers-template.json", "exam.html", "exam.md", "key.json"]
    assert set(key) == {"variant", "params", "answers", "points", "steps"}
    assert set(key["answers"]) == set(key["points"]) == set(key["steps"])
    md = (out / "exam.md").read_text()
    p = key["params"]
    assert f"$U = {p['U']:g}$ m/s" in md and f"$V_a = {p['Va']:g}$ m/s" in md
    page = (out / "exam.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and f"\\(U = {p['U']:g}\\)" in page


def test_key_values_from_independent_closed_forms(variant):
    _, key, _ = variant
    p, a = key["params"], key["answers"]
    delta = math.radians(p["delta_deg"])
    assert a["1a"]["turning_radius"] == pytest.approx(p["U"] / (p["K"] * delta), rel=1e-9)
    # LQR of 1c by scipy with Bryson's weights
    A = np.array([[0, p["U"], 0], [0, 0, 1], [0, 0, -1 / p["T"]]])
    b = np.array([[0], [0], [p["K"] / p["T"]]])
    Q, R = np.diag([1 / p["y_e_max"] ** 2, 0, 0]), 1 / math.radians(35) ** 2
    P = scipy.linalg.solve_continuous_are(A, b, Q, R)
    assert np.allclose(a["1c"]["K"], (b.T @ P / R).ravel(), rtol=1e-6)
    z = p["zeta"]
    wn = p["omega_b"] / math.sqrt(1 - 2 * z ** 2 + math.sqrt(4 * z ** 4 - 4 * z ** 2 + 2))
    assert a["1f"]["omega_n"] == pytest.approx(wn, rel=1e-9)
    assert a["1f"]["Kp"] == pytest.approx(p["T"] * wn ** 2 / p["K"], rel=1e-9)
    assert a["1f"]["Kd"] == pytest.approx((2 * z * wn * p["T"] - 1) / p["K"], rel=1e-9)
    assert np.allclose(a["2d"]["A_z"], [[-p["k1"], 1], [-1, -p["k2"]]])
    assert np.allclose(a["3e"]["K1"], 2 * p["zeta_ins"] * p["omega_ins"] * np.eye(3))
    assert np.allclose(a["3e"]["K2"], p["omega_ins"] ** 2 * np.eye(3))


def test_key_equals_gnc_sym_solve_on_the_same_numbers(variant):
    _, key, _ = variant
    sets = []
    for k, v in key["params"].items():
        sets += ["--set", f"{k}={v!r}"]
    run = subprocess.run([sys.executable, "-c", "import sys; from gnc_sym.cli import main; "
                          "sys.exit(main(sys.argv[1:]))", "solve", "--json", "--quiet", *sets],
                         capture_output=True, text=True, check=True, cwd=OUTSIDE)
    solved = json.loads(run.stdout)
    for q, fields in key["answers"].items():
        for f, v in fields.items():
            assert solved[q][ev.QUESTIONS[q][1][f]] == v, (q, f)
    for k, v in key["params"].items():
        assert solved["params"][k] == v


def test_grading_the_key_is_full_marks(variant, tmp_path, capsys):
    res, key, out = variant
    ans = tmp_path / "answers.json"
    ans.write_text(json.dumps({"variant": SEED, "answers": key["answers"]}))
    rc, stdout, _ = cli(capsys, "grade", "--key", str(out / "key.json"), "--answers", str(ans),
                        "--json")
    g = json.loads(stdout)["grade"]
    assert rc == 0 and set(g) == {"variant", "score", "max_score", "questions"}
    assert g["score"] == g["max_score"] == sum(key["points"].values()) == 80
    assert all(set(q) == {"question", "points", "max_points", "verdict", "feedback"}
               and q["verdict"] == "correct" for q in g["questions"])
    # the template (nothing filled in) is zero points, every question "missing"
    tpl = json.loads((out / "answers-template.json").read_text())
    g = teaching.grade(key, tpl)
    assert g["score"] == 0 and {q["verdict"] for q in g["questions"]} == {"missing"}


def _mistakes(key):
    """Typical student mistakes: question -> (changed answer, words the feedback must contain)."""
    p, a = key["params"], key["answers"]
    out = {}
    c = copy.deepcopy(a["1c"])
    c["A"][0][1] = -c["A"][0][1]                                   # sign of a Jacobian entry
    out["1c"] = (c, "entry (row 1, column 2)")
    out["1b"] = ({"psi_dot": "r", "y_e_dot": "psi"}, "y_e_dot")    # a missing factor U
    out["1e"] = ({**a["1e"], "linearised": "-Kp*y_e"}, "linearised")
    out["1a"] = ({"turning_radius": p["U"] / (p["K"] * p["delta_deg"])}, "turning_radius")  # deg
    d = copy.deepcopy(a["1d"])
    d["b"] = [0, 0, p["K"] / p["T"]]                               # ERRATA 4: b_a printed 3x1
    out["1d"] = (d, "b: must be a vector of 4 entries")
    out["2b"] = ({**a["2b"], "z1": "h"}, "z1")                     # ERRATA 16: z1 = h
    zeta = 0.1                                                     # ERRATA 8: printed zeta
    x = 1 - 2 * zeta ** 2 + math.sqrt(4 * zeta ** 4 - 4 * zeta ** 2 + 2)
    wn = p["omega_b"] / math.sqrt(x)
    out["1f"] = ({**a["1f"], "omega_n": wn, "Kp": p["T"] * wn ** 2 / p["K"],
                  "Kd": (2 * zeta * wn * p["T"] - 1) / p["K"]}, "omega_n")
    out["1f "] = ({**a["1f"], "transfer_numerator": "K*Kp"}, "transfer_numerator")  # ERRATA 7
    z = copy.deepcopy(a["2d"])
    z["A_z"][1][0] = -z["A_z"][1][0]                               # sign in the error dynamics
    out["2d"] = (z, "entry (row 2, column 1)")
    out["4c"] = ({"answer": "YES"}, "answer")
    return out


def test_each_typical_mistake_costs_exactly_its_sub_question(variant):
    _, key, _ = variant
    full = sum(key["points"].values())
    for q, (wrong, words) in _mistakes(key).items():
        q = q.strip()     # "1f " is a second mistake in 1f
        answers = {"answers": {**key["answers"], q: wrong}}
        g = teaching.grade(key, answers)
        assert g["score"] == full - key["points"][q], q
        bad = [r for r in g["questions"] if r["verdict"] != "correct"]
        assert [r["question"] for r in bad] == [q]
        assert words in bad[0]["feedback"], (q, bad[0]["feedback"])


def test_grade_refusals_are_one_line(variant, tmp_path, capsys):
    _, key, out = variant
    k = str(out / "key.json")
    cases = []
    f = tmp_path / "broken.json"
    f.write_text("{not json")
    cases.append((["grade", "--key", k, "--answers", str(f)], "answers"))
    f = tmp_path / "list.json"
    f.write_text("[1, 2]")
    cases.append((["grade", "--key", k, "--answers", str(f)], "answers"))
    f = tmp_path / "other.json"
    f.write_text(json.dumps({"variant": SEED + 1, "answers": {}}))
    cases.append((["grade", "--key", k, "--answers", str(f)], f"variant {SEED}"))
    cases.append((["grade", "--key", str(tmp_path / "none.json"), "--answers", str(f)], "key"))
    cases.append((["exam", "--variant", "1.5", "--out", str(tmp_path / "e")], "variant"))
    cases.append((["exam", "--variant", "seven", "--out", str(tmp_path / "e")], "variant"))
    cases.append((["exam", "--variant", "1", "--problems", "1,7", "--out", str(tmp_path / "e")],
                  "problems"))
    cases.append((["exam", "--variant", "1", "--out", str(out)], "not empty"))
    for argv, word in cases:
        rc, stdout, err = cli(capsys, *argv)
        assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1, (argv, err)
        assert word in err, (argv, err)
    assert not (tmp_path / "e").exists()


def test_same_seed_same_bytes_other_seed_differs(tmp_path, capsys):
    outs = []
    for seed, name in ((5, "a"), (5, "b"), (6, "c")):
        rc, stdout, _ = cli(capsys, "exam", "--variant", str(seed), "--problems", "1,4",
                            "--out", str(tmp_path / name), "--json", "--quiet")
        assert rc == 0 and json.loads(stdout)["exam"]["problems"] == ["1", "4"]
        outs.append({f: (tmp_path / name / f).read_bytes()
                     for f in ("exam.md", "exam.html", "key.json")})
    assert outs[0] == outs[1]
    assert all(outs[0][f] != outs[2][f] for f in outs[0])
    # seed 6's key equals gnc-sym solve --problem 1 on its numbers (another process)
    key = json.loads(outs[2]["key.json"])
    sets = [a for k in ev.RANGES["1"] for a in ("--set", f"{k}={key['params'][k]!r}")]
    run = subprocess.run([sys.executable, "-c", "import sys; from gnc_sym.cli import main; "
                          "sys.exit(main(sys.argv[1:]))", "solve", "--problem", "1", "--json",
                          "--quiet", *sets], capture_output=True, text=True, check=True,
                         cwd=OUTSIDE)
    solved = json.loads(run.stdout)
    for q in ("1a", "1b", "1c", "1d", "1e", "1f"):
        assert {f: solved[q][src] for f, src in ev.QUESTIONS[q][1].items()} == key["answers"][q]
    # --force writes into the existing folder
    rc, _, _ = cli(capsys, "exam", "--variant", "6", "--problems", "1", "--out",
                   str(tmp_path / "a"), "--force", "--quiet")
    assert rc == 0


def test_key_steps_come_from_the_derivation_record_when_installed(monkeypatch):
    import types

    steps = [{"statement": "r_ss = K delta", "latex": "r = K\\delta", "justification": "r_dot = 0",
              "value": 0.02}]

    class Derivation:
        def __init__(self, q, params):
            self.q, self.params = q, params

        def to_json(self):
            return {"question": self.q, "title": "t", "params": self.params, "steps": steps,
                    "answer": None}
    fake = types.ModuleType("gnc_sym.derivations.explain")
    fake.QUESTIONS = {"1a": "turning"}
    fake.explain = lambda q, params=None: Derivation(q, params)
    monkeypatch.setitem(sys.modules, "gnc_sym.derivations.explain", fake)
    assert ev.key_steps("1a", {"U": 5.0}) == steps
    assert ev.key_steps("4e", {}) == []          # a question the record does not explain
    monkeypatch.setitem(sys.modules, "gnc_sym.derivations.explain", None)   # not installed
    assert ev.key_steps("1a", {}) == []
