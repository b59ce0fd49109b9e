"""``explain``: every exam sub-question as a :class:`gnc_sym.derivation.Derivation`.

The steps are written by the problems' own reasoning (``derivations/problemN.py``, each
``answer(key, params, record=...)``) and by the engine operations it calls, for the exam's
parameters or any given by ``--set`` (the same names, rules and refusals as ``gnc-sym solve``).
The record's answer is the one ``gnc-sym solve --json`` gives for that key.

Usage::

    from gnc_sym.derivations.explain import explain, QUESTIONS
    d = explain("1f", {"zeta": 0.9})
    d.verify()          # every step follows from the one before
    d.to_json()         # {"question", "title", "params", "steps": [...], "answer"}
"""
from __future__ import annotations

from collections import OrderedDict

from gnc_sym.derivation import Derivation
from gnc_sym.errors import ParameterError

__all__ = ["QUESTIONS", "explain", "problem_of", "with_steps", "steps_markdown"]

#: Every sub-question of the exam (question id -> title), in the exam's order.
QUESTIONS = OrderedDict([
    ("1a", "Steady-state turning radius of the Nomoto ship"),
    ("1b", "When psi_dot = r and y_e_dot = U psi hold (small-angle reduction of the kinematics)"),
    ("1c", "Cross-track model A, b, c and the LQR with Bryson's weights"),
    ("1d", "LQR with integral action (augmented model)"),
    ("1e", "LOS cross-track dynamics, equilibrium, linearisation and stability"),
    ("1f", "PD heading autopilot by pole placement for a given bandwidth"),
    ("1g", "Block diagram: LOS guidance, PD autopilot, ship, cross-track kinematics"),
    ("1h", "Waypoints: circle of acceptance and lookahead LOS (simulated mission)"),
    ("2a", "When h_dot = u theta - w and theta_dot = q hold (small-angle reduction)"),
    ("2b", "Integrator backstepping for altitude with the elevator"),
    ("2c", "alpha1_dot in the states only"),
    ("2d", "Equilibrium, error dynamics z_dot = (-K + S) z and their stability"),
    ("2e", "Signals the backstepping law reads, and the sensors for them"),
    ("2f", "Robustness of the backstepping law to model errors (Monte Carlo)"),
    ("3a", "Sensors for the position and specific-force measurements"),
    ("3b", "z2 = v_b_dot + S(t) v_b - R(t)^T g_n + w2"),
    ("3c", "LTV Kalman-filter model A(t), B, C(t), D(t), E"),
    ("3d", "Accelerometer bias: the augmented LTV model and its observability"),
    ("3e", "The INS observer and its globally exponentially stable error dynamics"),
    ("3f", "Kalman filter against INS observer: run, compared"),
    ("4a", "Roll and pitch periods depend on the load condition (and sea state)"),
    ("4b", "Rudder lift at zero ship speed in the propeller slipstream"),
    ("4c", "Nomoto model with a constant disturbance: is integral action needed?"),
    ("4d", "Added mass and the location of the coordinate origin"),
    ("4e", "Coriolis (Munk) moment can destabilise a hull"),
])


def problem_of(question):
    """The problem number of a question id (``"2b"`` -> ``"2"``); refuses an unknown id."""
    if question not in QUESTIONS:
        raise ParameterError("question", f"must be one of {', '.join(QUESTIONS)}", question)
    return question[0]


def explain(question, params=None, data=None):
    """The derivation of one sub-question for the given parameters.

    Parameters
    ----------
    question : str
        A key of :data:`QUESTIONS` (``"1a"`` … ``"4e"``).
    params : dict, optional
        ``--set`` values of that question's problem (name -> number, or matrix text for
        Problem 3's ``M``, ``D``); checked as :func:`gnc_sym.cli.split_params` and the problem's
        ``resolve`` check them for ``solve``.

    data : dict, optional
        The ``data`` of a result ``solve`` returned for these parameters (its simulations), so
        that 2f and 3f do not run again (the report uses this).

    Returns
    -------
    gnc_sym.derivation.Derivation
        Steps written by the problem's reasoning and the engine; ``answer`` is the answer
        ``solve`` gives for ``question``; ``params`` the resolved parameters.

    Raises
    ------
    ParameterError
        Unknown question, unknown parameter, value out of its domain (as ``solve``).
    """
    from gnc_sym.cli import problem_module, split_params

    n = problem_of(question)
    per = split_params(dict(params or {}), (n,))
    mod = problem_module(n)
    d = Derivation(question, QUESTIONS[question])
    ans, p = mod.answer(question, per[n], record=d, data=data)
    d.params = dict(p)
    d.answer = ans
    return d


def _given(params):
    """Resolved parameters as ``--set`` values again (None: chosen by the problem, not given)."""
    return {k: v for k, v in (params or {}).items() if v is not None}


def steps_markdown(d):
    """The numbered steps of a derivation as Markdown (no title, no parameter line)."""
    lines = d.to_markdown().splitlines()
    start = next((i for i, ln in enumerate(lines) if ln[:1].isdigit()), len(lines))
    return "\n".join(lines[start:]).rstrip()


def with_steps(markdown, result, problem):
    """A problem's report section with each sub-question's derivation before its answer.

    After every heading ``### <q>…`` of ``markdown`` the steps of ``explain(q)`` at the result's
    parameters are inserted (as a numbered list with display math), then the section's own text
    (the answer) follows.

    Parameters
    ----------
    markdown : str
        The section (``problemN_report.report``).
    result : dict
        The problem's solved result (``params`` and, if present, ``data``).
    problem : str
        The problem number.
    """
    params = _given(result.get("params"))
    data = getattr(result, "data", None)
    out = []
    for line in markdown.splitlines():
        out.append(line)
        m = line.startswith("### ") and line[4:6]
        if m and m in QUESTIONS and m[0] == str(problem):
            d = explain(m, params, data=data)
            out += ["", f"**Derivation** (`gnc-sym explain {m}`; every step checked by "
                        "`Derivation.verify`):", "", steps_markdown(d), "", "**Answer**"]
    return "\n".join(out)
