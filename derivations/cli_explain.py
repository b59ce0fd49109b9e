"""``gnc-sym explain QUESTION [--set NAME=VALUE]... [--format md|latex|json] [--json]``.

Prints the derivation of one exam sub-question (:func:`gnc_sym.derivations.explain.explain`):
Markdown (default), LaTeX, or with ``--json`` / ``--format json`` one JSON object
``{"explain": {"question", "title", "params", "steps": [{"statement", "latex", "justification",
"value"}], "answer"}}``. An unknown question is refused in one line listing the valid ones (exit
2); ``--set`` follows ``solve``'s rules. Thin on purpose: the heavy modules are imported inside
:func:`run`.
"""
from gnc_sym.cli import Command, parse_sets, print_json

FORMATS = ("md", "latex", "json")


def add_arguments(p):
    """Arguments of ``gnc-sym explain``."""
    p.add_argument("question", help="an exam sub-question: 1a-1h, 2a-2f, 3a-3f, 4a-4e")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                   help="a parameter of the question's problem (as for solve)")
    p.add_argument("--format", default=None, help="md (default), latex or json")
    p.add_argument("--json", action="store_true", help="the same as --format json")


def run(args):
    """Check the question and format, derive, print."""
    from gnc_sym.errors import ParameterError
    from gnc_sym.derivations.explain import QUESTIONS, explain

    if args.question not in QUESTIONS:
        raise ParameterError("question", f"must be one of {', '.join(QUESTIONS)}", args.question)
    fmt = "json" if args.json else (args.format or "md")
    if fmt not in FORMATS:
        raise ParameterError("format", f"must be one of {', '.join(FORMATS)}", fmt)
    if args.json and args.format not in (None, "json"):
        raise ParameterError("format", "contradicts --json (give one of them)", args.format)
    d = explain(args.question, parse_sets(args.set))
    if fmt == "json":
        print_json({"explain": d.to_json()})
    elif fmt == "latex":
        print(d.to_latex())
    else:
        print(d.to_markdown())
    return 0


COMMANDS = {"explain": Command("the derivation of one exam sub-question, step by step "
                               "(Markdown, LaTeX or JSON)", add_arguments, run)}
