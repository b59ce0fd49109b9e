"""``gnc-sym exam`` and ``gnc-sym grade``: an exam variant per student, and its answers graded.

Thin on purpose (the CLI imports every ``cli_*`` module to build its parser): the work is in
:mod:`gnc_sym.derivations.exam_variant` and :mod:`gnc_sym.teaching`, imported inside ``run``.

- ``gnc-sym exam --variant SEED --out DIR [--problems 1,2,3,4] [--force] [--json]`` writes
  DIR/exam.md, DIR/exam.html, DIR/key.json and DIR/answers-template.json; ``--json`` prints
  ``{"exam": {"variant", "problems", "params", "files"}}``.
- ``gnc-sym grade --key DIR/key.json --answers ANSWERS.json [--json]`` prints
  ``{"grade": {"variant", "score", "max_score", "questions": [{"question", "points",
  "max_points", "verdict", "feedback"}]}}`` (with ``--json``; a table otherwise).

Refusals (one line, exit 2, before any work or write): a seed that is not a non-negative
integer, an unknown problem, a non-empty DIR without ``--force``, a key or answers file that is
missing, not JSON or of the wrong shape, answers for another variant.
"""
from __future__ import annotations

from gnc_sym.cli import Command, print_json


def _exam_args(p):
    p.add_argument("--variant", required=True, metavar="SEED", help="the variant's seed (integer >= 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the exam text and key")
    p.add_argument("--problems", default="1,2,3,4", help="comma-separated problems (default 1,2,3,4)")
    p.add_argument("--force", action="store_true", help="write into a non-empty folder")
    p.add_argument("--json", action="store_true",
                   help='print {"exam": {"variant", "problems", "params", "files"}}')
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def _run_exam(args):
    from gnc_sym.derivations import exam_variant
    from gnc_sym.io import prepare_out_dir

    seed = exam_variant.check_seed(args.variant)
    problems = exam_variant.check_problems(args.problems)
    prepare_out_dir(args.out, force=args.force, create=False)   # refuse before any work
    res = exam_variant.write_variant(seed, args.out, problems, force=args.force)
    if args.json:
        print_json({"exam": res})
    else:
        print(f"variant {res['variant']} (problems {', '.join(res['problems'])}):")
        for f in res["files"]:
            print(f"  {f}")
    return 0


def _grade_args(p):
    p.add_argument("--key", required=True, metavar="KEY.json", help="the variant's key.json")
    p.add_argument("--answers", required=True, metavar="ANSWERS.json",
                   help='the student\'s {"variant", "answers": {QUESTION: {field: value}}}')
    p.add_argument("--json", action="store_true",
                   help='print {"grade": {"variant", "score", "max_score", "questions"}}')


def _run_grade(args):
    from gnc_sym import teaching

    key = teaching.load_key(args.key)
    answers = teaching.load_answers(args.answers, key)
    res = teaching.grade(key, answers)
    if args.json:
        print_json({"grade": res})
        return 0
    print(f"variant {res['variant']}: {res['score']:g} / {res['max_score']:g} points")
    for q in res["questions"]:
        print(f"  {q['question']}: {q['points']:g}/{q['max_points']:g} {q['verdict']}: "
              f"{q['feedback']}")
    return 0


COMMANDS = {
    "exam": Command("write an exam variant (text with the student's numbers, and its key)",
                    _exam_args, _run_exam),
    "grade": Command("grade a student's answers against a variant's key", _grade_args, _run_grade),
}
