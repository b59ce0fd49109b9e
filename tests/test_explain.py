"""gnc-sym explain: every sub-question of the exam has a derivation whose every step verifies (at
the exam's parameters and at another set), whose answer is solve's, and the CLI contract."""
import functools
import io
import json
import re
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from gnc_sym.cli import main, solve_all
from gnc_sym.derivations.explain import QUESTIONS, explain

#: another parameter set per problem (each value inside its domain, the designs realisable)
OTHER = {
    "1": {"T": 30.0, "K": 0.08, "U": 7.0, "zeta": 0.9, "omega_b": 0.25, "delta_deg": 15.0,
          "Kp_los": 0.02},
    "2": {"Va": 30.0, "k1": 0.8, "k2": 1.5, "h_d": 120.0},
    "3": {"phi": -0.2, "theta": 0.1, "psi": 2.0, "r": -0.03, "omega_ins": 0.4, "zeta_ins": 0.7},
    "4": {"payload_4a": 20.0, "delta_deg_4b": 15.0, "d_4c": 0.05, "U_4e": 2.0},
}

#: measured run times are not part of an answer that can be compared between two runs
TIMINGS = {"wall_time_s", "ns_per_step"}

EXAM = Path("/work/shared/seed/exam-with-solutions.md")


@functools.lru_cache(maxsize=None)
def _solved(n):
    merged, _ = solve_all((n,), {})
    return merged


@functools.lru_cache(maxsize=None)
def _explained(q, other):
    return explain(q, OTHER[q[0]] if other else None)


@functools.lru_cache(maxsize=None)
def _verified(q, other):
    """The number of checks ``verify()`` made on the shared derivation of ``_explained``: it is
    verified once per session (verify is deterministic, its random points have seed 0), not once
    per test that needs it verified."""
    return _explained(q, other).verify()


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    if isinstance(obj, str):   # a timing quoted in a sentence (3f's comparison)
        return re.sub(r"[\d.]+ ns", "<t> ns", obj)
    return obj


def test_questions_are_the_exams_sub_questions():
    assert len(QUESTIONS) == 25
    assert list(QUESTIONS)[:8] == [f"1{c}" for c in "abcdefgh"]
    if EXAM.exists():   # the exam text: "1a (2%) ..." starts every sub-question
        ids = re.findall(r"^(\d[a-h]) \(\d+%\)", EXAM.read_text(), flags=re.M)
        assert ids == list(QUESTIONS)


@pytest.mark.parametrize("q", list(QUESTIONS))
@pytest.mark.parametrize("other", [False, True], ids=["exam", "other"])
def test_every_step_verifies(q, other):
    d = _explained(q, other)
    assert d.question == q and d.title == QUESTIONS[q] and len(d.steps) >= 2
    assert all(st.statement and (st.equation is not None or st.value is not None)
               for st in d.steps)
    _verified(q, other)
    if other:
        for k, v in OTHER[q[0]].items():
            assert d.params[k] == pytest.approx(v)


@pytest.mark.parametrize("q", list(QUESTIONS))
def test_answer_is_solves(q):
    d = _explained(q, False)
    got = _strip(json.loads(json.dumps(d.to_json()["answer"])))
    assert got == _strip(_solved(q[0])[q])


def test_the_derivations_have_checked_steps():
    """The symbolic sub-questions check most of their steps (not only state them)."""
    for q in ("1a", "1b", "1c", "1d", "1e", "1f", "2a", "2b", "2c", "2d", "3c", "3e", "4c"):
        assert _verified(q, False) >= 2, q
    assert _verified("3b", False) >= 1   # eq. (32) at random points


def test_a_broken_step_of_an_exam_derivation_fails():
    from gnc_sym.derivation import DerivationError
    import sympy as sp

    d = explain("1f")
    i = next(i for i, st in enumerate(d.steps) if st.follows == "solve")
    lhs = d.steps[i].equation[0].lhs
    d.steps[i].equation = (sp.Eq(lhs, 2 * d.steps[i].equation[0].rhs), d.steps[i].equation[1])
    with pytest.raises(DerivationError, match=f"step {i + 1}"):
        d.verify()


def _cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue(), err.getvalue()


def test_cli_json_contract():
    rc, out, err = _cli("explain", "1a", "--set", "U=5", "--json")
    assert rc == 0
    j = json.loads(out)
    assert list(j) == ["explain"]
    e = j["explain"]
    assert list(e) == ["question", "title", "params", "steps", "answer"]
    assert e["question"] == "1a" and e["params"]["U"] == 5.0
    assert all(list(s) == ["statement", "latex", "justification", "value"] for s in e["steps"])
    # R = U/(K delta) = 5 / (0.1 * 10 pi/180), by hand
    assert e["answer"]["turning_radius"] == pytest.approx(5 / (0.1 * 10 * 3.141592653589793 / 180))
    rc, out2, _ = _cli("explain", "1a", "--set", "U=5", "--format", "json")
    assert rc == 0 and json.loads(out2) == j


def test_cli_formats():
    rc, md, _ = _cli("explain", "2c")
    assert rc == 0 and "$$" in md and "alpha" in md
    rc, tex, _ = _cli("explain", "2c", "--format", "latex")
    assert rc == 0 and r"\begin{enumerate}" in tex


@pytest.mark.parametrize("argv, name", [
    (("explain", "5a"), "question"),
    (("explain", "1a", "--set", "nope=1"), "nope"),
    (("explain", "1a", "--set", "T=-1"), "T"),
    (("explain", "1f", "--set", "zeta=0.1"), "zeta"),
    (("explain", "1a", "--format", "pdf"), "format"),
    (("explain", "2b", "--set", "T=3"), "T"),       # a Problem 1 name given to Problem 2
])
def test_cli_refusals(argv, name):
    rc, out, err = _cli(*argv)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and name in err
    if name == "question":
        assert all(q in err for q in QUESTIONS)


def test_report_sections_get_the_steps_before_the_answer():
    from gnc_sym.derivations.explain import with_steps

    md = with_steps("### 1a Steady-state turning\n\nthe answer: R = 573 m\n\n### Other\nx",
                    {"params": {"U": 5.0, "Delta": None}}, "1")
    lines = md.splitlines()
    i, j = lines.index("**Answer**"), lines.index("the answer: R = 573 m")
    assert lines[0].startswith("### 1a") and "gnc-sym explain 1a" in md and i < j
    assert md.count("$$") >= 2 and "### Other\nx" in md
    assert "1. The Nomoto model" in md


#: the sub-questions whose every step is checked: (question, most prose-marked steps allowed)
DEEPENED = {"1h": 2, "2e": 2, "2f": 3, "3a": 2, "3b": 0, "4a": 3, "4b": 1}

@pytest.mark.parametrize("q", list(DEEPENED))
def test_deepened_questions_check_every_step(q):
    _verified(q, False), _verified(q, True)       # st.checks are counted by verify()
    d = _explained(q, False)
    assert d.unchecked() == [], [st.statement for st in d.unchecked()]
    assert len(d.prose()) <= DEEPENED[q]
    assert all(st.checks >= 1 for st in d.steps if not st.prose)
    d = _explained(q, True)   # at another parameter set too
    assert d.unchecked() == [] and len(d.prose()) <= DEEPENED[q]


@pytest.mark.parametrize("q", list(QUESTIONS))
def test_no_sub_question_has_an_unchecked_step(q):
    """Every step of every sub-question is checked by verify or marked prose (rare)."""
    _verified(q, False)
    d = _explained(q, False)
    assert [st.statement for st in d.unchecked()] == []
    assert len(d.prose()) <= 3   # prose-marked steps stay rare


def test_3f_error_recursion_is_derived_and_a_broken_step_fails():
    """e_{k+1} = (I - K H) Phi e_k + noise from the plant and the filter: the first form against
    the engine's Kalman filter at numbers, the rest by SymPy; a gain off by 1 % or a noise term
    dropped no longer follows."""
    from gnc_sym.derivation import DerivationError
    import sympy as sp

    d = _explained("3f", False)            # the shared derivation, verified once
    i = next(i for i, st in enumerate(d.steps) if st.statement.startswith("The error after the"))
    assert [st.follows for st in d.steps[i:i + 4]] == [None, "simplify", "substitution",
                                                       "substitution"]
    _verified("3f", False)
    assert all(st.checks == 1 for st in d.steps[i:i + 5])
    for j, change in ((i, lambda r, s: r.xreplace({s["K"]: 1.01 * s["K"]})),
                      (i + 1, lambda r, s: r - s["w_k"])):
        d = explain("3f")
        eq_ = d.steps[j].equation
        syms = {str(x): x for x in eq_.rhs.free_symbols}
        d.steps[j].equation = sp.Eq(eq_.lhs, change(eq_.rhs, syms), evaluate=False)
        with pytest.raises(DerivationError, match=f"step {j + 1} "):
            d.verify()


def test_a_broken_measurement_of_3a_fails():
    """3a's z2 written with the wrong sign of gravity no longer matches the vehicle model."""
    from gnc_sym.derivation import DerivationError
    import sympy as sp

    d = explain("3a")
    i = next(i for i, st in enumerate(d.steps) if st.statement.startswith("z2 = v_b_dot"))
    g = sp.Matrix(sp.symbols("g_N g_E g_D"))
    eq_ = d.steps[i].equation
    d.steps[i].equation = sp.Eq(eq_.lhs, eq_.rhs + sp.Matrix([0, 0, 2 * g[2]]),
                                evaluate=False)
    with pytest.raises(DerivationError, match=f"step {i + 1}"):
        d.verify()
    d = explain("3a")   # a model equation read wrongly (a coefficient off by 1 %)
    eq_ = d.steps[0].equation
    d.steps[0].equation = sp.Eq(eq_.lhs, 1.01 * eq_.rhs, evaluate=False)
    with pytest.raises(DerivationError, match="step 1 "):
        d.verify()


def test_a_wrong_signal_list_of_2e_fails():
    from gnc_sym.derivation import DerivationError
    import sympy as sp

    d = explain("2e")
    i = next(i for i, st in enumerate(d.steps) if st.follows == "free_symbols")
    assert {str(x) for x in d.steps[i].equation.rhs} >= {"h", "h_d", "w"}
    d.steps[i].equation = sp.Eq(d.steps[i].equation.lhs,
                                sp.FiniteSet(*[x for x in d.steps[i].equation.rhs
                                               if str(x) != "h_d"]), evaluate=False)
    with pytest.raises(DerivationError, match=f"step {i + 1}"):
        d.verify()
