"""Exam variants: the exam with one student's numbers, its text (Markdown with LaTeX, HTML) and key.

A variant is parameters, nothing else (DESIGN.md, third round): the numbers are drawn by
:func:`gnc_sym.teaching.draw_parameters` from :data:`RANGES` (a :class:`numpy.random.Generator`
seeded by ``(seed, problem)``, so a problem's numbers do not depend on which other problems are
selected); a draw is well-posed when the refusals ``solve`` itself makes accept it
(:func:`well_posed`: each problem's ``resolve``, the PD design of 1f, the wings-level trim of 2b,
the INS design of 3e, the PD design of 4c), otherwise it is redrawn. The key's answers are then
taken from one :func:`gnc_sym.cli.solve_all` call on those numbers, so they are the answers of
``gnc-sym solve --set ...`` (the same code), and its derivation steps from
:func:`key_steps` (the derivation record, where it is installed).

The ranges (every one inside the problem's own domain and physical ranges):

- Problem 1: T 10–60 s, K 0.05–0.3 1/s, U 4–12 m/s (0.5 steps), δ 5–20° (1° steps),
  ζ 0.8–1.2, ω_b 0.15–0.5 rad/s, K_p (LOS) 0.005–0.05 1/m, y_e,max 5–20 m (1 m steps): the PD
  design has K_d > 0 (2ζω_nT > 1 holds on the whole box) and the acceptance radius stays shorter
  than a leg.
- Problem 2: V_a 25–45 m/s (1 m/s steps; stall ≈ 15.3 m/s, a trim exists with the throttle in
  [0, 1]), h_d 120–250 m (10 m steps), k1 0.2–1.0 1/s, k2 1–4 1/s (positive: GES of (z1, z2)).
- Problem 3: φ, θ −0.3–0.3 rad, ψ −3–3 rad, p, q, r −0.1–0.1 rad/s (two decimals; θ far from
  ±π/2), ω 0.1–0.5 rad/s and ζ 0.6–1.0 of the INS error dynamics (3e).
- Problem 4: payload 10–45 kg (5 kg steps), d 1–5° (the wind disturbance of 4c), ω_n 0.05–0.2
  rad/s (K_d > 0 needs ω_n > 1/(2T) = 0.023), U 1–3 m/s (4e).

Sub-questions whose answer is an explanation or a drawing (1g, 1h, 2f, 3a, 3b, 3f) are marked
for the teacher in the text and are not in the key.
"""
from __future__ import annotations

import html
import json
import math

from gnc_sym.errors import DesignError, ParameterError

__all__ = ["RANGES", "QUESTIONS", "MANUAL", "check_seed", "check_problems", "draw", "well_posed",
           "make_key", "key_steps", "solve_variant", "render_markdown", "render_html",
           "answers_template", "write_variant"]

#: Drawn parameters per problem (see the module docstring): name -> spec of draw_parameters.
RANGES = {
    "1": {"T": {"range": (10.0, 60.0), "digits": 2}, "K": {"range": (0.05, 0.3), "digits": 2},
          "U": {"range": (4.0, 12.0), "step": 0.5}, "delta_deg": {"range": (5.0, 20.0), "step": 1},
          "zeta": {"range": (0.8, 1.2), "digits": 2}, "omega_b": {"range": (0.15, 0.5), "digits": 2},
          "Kp_los": {"range": (0.005, 0.05), "digits": 2},
          "y_e_max": {"range": (5.0, 20.0), "step": 1}},
    "2": {"Va": {"range": (25.0, 45.0), "step": 1}, "h_d": {"range": (120.0, 250.0), "step": 10},
          "k1": {"range": (0.2, 1.0), "digits": 2}, "k2": {"range": (1.0, 4.0), "digits": 2}},
    "3": {"phi": {"range": (-0.3, 0.3), "step": 0.01}, "theta": {"range": (-0.3, 0.3), "step": 0.01},
          "psi": {"range": (-3.0, 3.0), "step": 0.01}, "p": {"range": (-0.1, 0.1), "step": 0.01},
          "q": {"range": (-0.1, 0.1), "step": 0.01}, "r": {"range": (-0.1, 0.1), "step": 0.01},
          "omega_ins": {"range": (0.1, 0.5), "digits": 2},
          "zeta_ins": {"range": (0.6, 1.0), "digits": 2}},
    "4": {"payload_4a": {"range": (10.0, 45.0), "step": 5}, "d_deg_4c": {"range": (1.0, 5.0), "step": 0.5},
          "omega_n_4c": {"range": (0.05, 0.2), "digits": 2}, "U_4e": {"range": (1.0, 3.0), "step": 0.5}},
}

#: Autograded sub-questions: id -> (points of the exam, {answer field: field of solve's result}).
QUESTIONS = {
    "1a": (2, {"turning_radius": "turning_radius"}),
    "1b": (2, {"psi_dot": "psi_dot", "y_e_dot": "y_e_dot"}),
    "1c": (5, {"A": "A", "b": "b", "c": "c", "K": "K"}),
    "1d": (5, {"A": "A", "b": "b", "c": "c", "K": "K"}),
    "1e": (8, {"f": "f", "equilibrium": "equilibrium", "linearised": "linearised"}),
    "1f": (5, {"transfer_numerator": "transfer_numerator", "omega_n": "omega_n", "Kp": "Kp",
               "Kd": "Kd"}),
    "2a": (4, {"h_dot": "h_dot", "theta_dot": "theta_dot"}),
    "2b": (8, {"z1": "z1", "alpha1": "alpha1", "delta_e": "delta_e", "V_dot": "V_dot"}),
    "2c": (2, {"alpha1_dot": "alpha1_dot"}),
    "2d": (6, {"equilibrium": "equilibrium", "A_z": "A_z"}),
    "2e": (3, {"signals": "signals"}),
    "3c": (8, {"A_t": "A_t", "C_t": "C_t"}),
    "3d": (6, {"A_t": "A_t", "observable": "observable"}),
    "3e": (6, {"K1": "K1", "K2": "K2"}),
    "4a": (2, {"answer": "answer"}), "4b": (2, {"answer": "answer"}),
    "4c": (2, {"answer": "answer"}), "4d": (2, {"answer": "answer"}),
    "4e": (2, {"answer": "answer"}),
}

#: Sub-questions graded by the teacher (explanations, drawings): id -> points.
MANUAL = {"1g": 3, "1h": 5, "2f": 2, "3a": 2, "3b": 4, "3f": 4}


def _solve_params(problem, drawn):
    """The ``--set`` values of a problem from its drawn numbers (degrees made radians at the edge)."""
    p = dict(drawn)
    if problem == "4":
        p["d_4c"] = math.radians(p.pop("d_deg_4c"))
    return p


def well_posed(problem, drawn):
    """Refuse a draw exactly as ``solve`` would: ParameterError / DesignError, else None.

    Problem 1: :func:`problem1.resolve`, δ within the rudder limit, the PD design of 1f
    (:func:`gnc_sym.design.omega_n_from_bandwidth`, :func:`gnc_sym.models.ship.nomoto_pd_gains`:
    K_d < 0 is refused). Problem 2: the domains and ranges, and the wings-level trim at V_a
    (:func:`gnc_sym.models.uav.trim`). Problem 3: :func:`problem3.resolve` (θ ≠ ±π/2) and the INS
    gains of 3e. Problem 4: the domains, and the PD design of 4c (:func:`problem4.nomoto_gains`).
    """
    from gnc_sym.io import check_ranges, resolve_params

    p = _solve_params(problem, drawn)
    if problem == "1":
        from gnc_sym.derivations import problem1
        from gnc_sym.design import omega_n_from_bandwidth
        from gnc_sym.models import ship

        r = problem1.resolve(p)
        if abs(r["delta_deg"]) > r["delta_max_deg"]:
            raise ParameterError("delta_deg", "must be within the rudder limit", r["delta_deg"])
        ship.nomoto_pd_gains(r["T"], r["K"], r["zeta"],
                             float(omega_n_from_bandwidth(r["zeta"], r["omega_b"])))
    elif problem == "2":
        from gnc_sym.derivations import problem2
        from gnc_sym.models import uav

        r = check_ranges(resolve_params(problem2.PARAMS, p), problem2.RANGES)
        try:
            uav.trim(r["Va"], h=problem2.LOOP["h0"])
        except DesignError as e:
            raise DesignError(f"parameter 'Va': {e}") from None
    elif problem == "3":
        from gnc_sym.derivations import problem3

        r, *_ = problem3.resolve(p)
        problem3.ins_design(r["omega_ins"], r["zeta_ins"])
    elif problem == "4":
        from gnc_sym.derivations import problem4

        r = check_ranges(resolve_params(problem4.PARAMS, p), problem4.RANGES)
        problem4.nomoto_gains(22.0, 0.1, r["omega_n_4c"])
    else:
        raise ParameterError("problems", f"unknown problem '{problem}' (known: 1, 2, 3, 4)")


def check_seed(seed):
    """The variant seed as an int: a non-negative integer (also given as its text), else a
    ParameterError naming ``variant``."""
    if isinstance(seed, str):
        s = seed.strip()
        if not s.isdigit():
            raise ParameterError("variant", "must be a non-negative integer (the seed)", seed)
        return int(s)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("variant", "must be a non-negative integer (the seed)", seed)
    return seed


def check_problems(problems):
    """Problems as a tuple of ids ('1'..'4'): a text '1,3' or a sequence; unknown is refused."""
    if problems is None:
        return tuple(RANGES)
    if isinstance(problems, str):
        problems = [p.strip() for p in problems.split(",")]
    out = []
    for p in problems:
        p = str(p).strip()
        if p not in RANGES:
            raise ParameterError("problems", f"unknown problem '{p}' (known: "
                                 f"{', '.join(RANGES)}, comma-separated)")
        if p not in out:
            out.append(p)
    if not out:
        raise ParameterError("problems", "must name at least one problem")
    return tuple(sorted(out))


def draw(seed, problems=None, attempt=0):
    """The drawn numbers of variant ``seed``: {problem: {name: value}} (well-posed draws).

    ``attempt`` > 0 skips that many accepted draws of every problem (used when the full solve
    refuses a draw the cheap checks accepted).
    """
    import numpy as np

    from gnc_sym.teaching import draw_parameters

    seed = check_seed(seed)
    out = {}
    for n in check_problems(problems):
        rng = np.random.default_rng([seed, int(n), attempt])
        out[n], _ = draw_parameters(RANGES[n], rng, accept=lambda p, n=n: well_posed(n, p))
    return out


def key_steps(question, params):
    """The derivation steps of one sub-question for the key: ``explain(question, params)``'s steps
    (gnc_sym.derivations.explain, the derivation record) when it is installed, else ``[]`` (the
    key then carries the solved answers only)."""
    try:
        from gnc_sym.derivations.explain import QUESTIONS as EXPLAINED, explain
    except ImportError:
        return []
    if question not in EXPLAINED:
        return []
    from gnc_sym.errors import GncError
    from gnc_sym.io import to_jsonable

    try:
        return to_jsonable(explain(question, params).to_json()["steps"])
    except GncError:   # the record refuses these numbers: the key keeps the solved answer only
        return []


def make_key(seed, drawn, solved):
    """The key (contract of issue 20) from the drawn numbers and one ``solve_all`` result."""
    qs = [q for q in QUESTIONS if q[0] in drawn]
    answers = {q: {f: solved[q][src] for f, src in QUESTIONS[q][1].items()} for q in qs}
    params = {}
    for n in sorted(drawn):
        params.update(_solve_params(n, drawn[n]))
    steps = {q: key_steps(q, _solve_params(q[0], drawn[q[0]])) for q in qs}
    return {"variant": seed, "params": params, "answers": answers,
            "points": {q: QUESTIONS[q][0] for q in qs}, "steps": steps}


def solve_variant(seed, problems=None, max_attempts=5):
    """Draw variant ``seed`` and solve it with one :func:`gnc_sym.cli.solve_all` call.

    Returns ``(drawn, key)``. A draw the full solve refuses (ParameterError/DesignError) is
    redrawn (the next ``attempt``).
    """
    from gnc_sym.cli import solve_all

    problems = check_problems(problems)
    seed = check_seed(seed)
    last = None
    for attempt in range(max_attempts):
        drawn = draw(seed, problems, attempt)
        sets = {}
        for n in problems:
            sets.update(_solve_params(n, drawn[n]))
        try:
            merged, _ = solve_all(problems, sets)
        except (ParameterError, DesignError) as e:
            last = e
            continue
        return drawn, make_key(seed, drawn, merged)
    raise DesignError(f"variant {seed}: every draw was refused by solve (last: {last})")


# ------------------------------------------------------------------------------------------------
# the text
# ------------------------------------------------------------------------------------------------

def _g(v):
    return f"{v:g}"


def _texts(n, p, M=None, D=None):
    """The sub-questions of problem ``n`` with the drawn numbers ``p``: list of (id, Markdown)."""
    if n == "1":
        return [
            ("1a", f"The ship moves at $U = {_g(p['U'])}$ m/s. What is the steady-state turning "
                   f"radius for a rudder angle $\\delta = {_g(p['delta_deg'])}^\\circ$? "
                   "*Answer:* `turning_radius` (m)."),
            ("1b", "The ship tracks a straight line along the x (North) axis at constant "
                   "$U$. Under which conditions are $\\dot\\psi = r$ and $\\dot y_e = U\\psi$ good "
                   "approximations? *Answer:* `psi_dot`, `y_e_dot` (expressions in `U`, `psi`, "
                   "`r`)."),
            ("1c", "Find $\\mathbf A$, $\\mathbf b$, $\\mathbf c$ of $\\dot{\\mathbf x} = "
                   "\\mathbf A\\mathbf x + \\mathbf b\\delta$, $y_e = \\mathbf c^\\top\\mathbf x$ "
                   "with $\\mathbf x = [y_e, \\psi, r]^\\top$, and the LQR gain $\\mathbf K$ "
                   "($\\delta = -\\mathbf K\\mathbf x$) with Bryson's weights: "
                   f"$\\mathbf Q = \\mathrm{{diag}}(1/y_{{e,\\max}}^2, 0, 0)$, $y_{{e,\\max}} = "
                   f"{_g(p['y_e_max'])}$ m, $R = 1/\\delta_{{\\max}}^2$, $\\delta_{{\\max}} = 35^\\circ$. "
                   "*Answer:* `A`, `b`, `c`, `K` (numbers, or entries in `U`, `T`, `K`)."),
            ("1d", "Augment the model with the integral state $\\dot z = y_e$, $\\mathbf x_a = "
                   "[z, y_e, \\psi, r]^\\top$: find $\\mathbf A_a$, $\\mathbf b_a$, $\\mathbf c_a$ "
                   "and the LQR gain with $\\mathbf Q_a = \\mathrm{diag}(1/z_{\\max}^2, "
                   "1/y_{e,\\max}^2, 0, 0)$, $z_{\\max} = 500$ m s, $R$ as in 1c. "
                   "*Answer:* `A`, `b`, `c`, `K`."),
            ("1e", "With $\\dot y_e = U\\sin\\psi$ and the LOS law $\\psi_d = \\tan^{-1}(-K_p y_e)$ "
                   f"($K_p = {_g(p['Kp_los'])}$ 1/m), $\\psi = \\psi_d$: find $f(y_e, U)$ in "
                   "$\\dot y_e = f$, its equilibrium and its linearisation there; when is it "
                   "exponentially stable? *Answer:* `f`, `linearised` (in `U`, `Kp`, `y_e`), "
                   "`equilibrium` (m)."),
            ("1f", "Design a PD autopilot $\\delta = -K_p(\\psi - \\psi_d) - K_d r$ for "
                   f"$T\\dot r + r = K\\delta$ ($T = {_g(p['T'])}$ s, $K = {_g(p['K'])}$ 1/s) by "
                   "pole placement, so that $\\psi/\\psi_d = \\omega_n^2/(s^2 + 2\\zeta\\omega_n s "
                   f"+ \\omega_n^2)$ with $\\zeta = {_g(p['zeta'])}$ and the closed-loop bandwidth "
                   f"$\\omega_b = {_g(p['omega_b'])}$ rad/s. *Answer:* `transfer_numerator` (the "
                   "numerator of $\\psi/\\psi_d$ in `K`, `Kp`, `T`), `omega_n`, `Kp`, `Kd`."),
            ("1g", "Draw a block diagram combining the LOS guidance of 1e with the autopilot of "
                   "1f. *(Graded by the teacher.)*"),
            ("1h", "Extend the guidance to a path of several straight segments (waypoints, circle "
                   "of acceptance); give the equations and a block diagram. *(Graded by the "
                   "teacher.)*"),
        ]
    if n == "2":
        return [
            ("2a", "Under which conditions are $\\dot h = u\\theta - w$ and $\\dot\\theta = q$ "
                   "good approximations of the UAV's altitude kinematics? *Answer:* `h_dot`, "
                   "`theta_dot`."),
            ("2b", f"The airspeed is held at $V_a = {_g(p['Va'])}$ m/s, $\\dot u = 0$. Design a "
                   "backstepping altitude controller with the elevator $\\delta_e$ for "
                   f"$h_d = {_g(p['h_d'])}$ m, gains $k_1 = {_g(p['k1'])}$, $k_2 = {_g(p['k2'])}$ "
                   "1/s, writing $\\dot w = f + b\\,\\delta_e$. *Answer:* `z1`, `alpha1` (in "
                   "`k1`, `z1`, `u`, `theta`), `delta_e` (in `z1`, `z2`, `k2`, `alpha1_dot`, `f`, "
                   "`b`), `V_dot` (in `k1`, `k2`, `z1`, `z2`)."),
            ("2c", "Write $\\dot\\alpha_1$ as a function of the states only. *Answer:* "
                   "`alpha1_dot` (in `k1`, `u`, `w`, `theta`, `q`)."),
            ("2d", "What is the equilibrium of the error system $(z_1, z_2)$? Write "
                   "$\\dot{\\mathbf z} = \\mathbf A_z\\mathbf z$ with the numbers of 2b and "
                   "discuss its stability (Lyapunov). *Answer:* `equilibrium`, `A_z`."),
            ("2e", "Which signals does the control law read (and which sensors provide them)? "
                   "*Answer:* `signals` (a list of state names, plus `h_d`)."),
            ("2f", "Is the backstepping controller robust? Explain. *(Graded by the teacher.)*"),
        ]
    if n == "3":
        ang = (f"$\\phi = {_g(p['phi'])}$, $\\theta = {_g(p['theta'])}$, $\\psi = "
               f"{_g(p['psi'])}$ rad, $p = {_g(p['p'])}$, $q = {_g(p['q'])}$, $r = "
               f"{_g(p['r'])}$ rad/s")
        mats = ""
        if M is not None:
            mats = (" The vehicle's $\\mathbf M = " + _bmatrix(M) + "$ kg and $\\mathbf D = "
                    + _bmatrix(D) + "$ kg/s.")
        return [
            ("3a", "Which sensors give $\\mathbf z_1$ (position) and $\\mathbf z_2$ (specific "
                   "force) on underwater vehicles and on surface ships? *(Graded by the teacher.)*"),
            ("3b", "Show that $\\mathbf z_2 = \\dot{\\mathbf v}^b + \\mathbf S(t)\\mathbf v^b - "
                   "\\mathbf R(t)^\\top\\mathbf g^n + \\mathbf w_2$. *(Graded by the teacher.)*"),
            ("3c", "Find $\\mathbf A(t)$, $\\mathbf B$, $\\mathbf C(t)$, $\\mathbf D(t)$ of the LTV "
                   "model with $\\mathbf x = [\\mathbf p^n; \\mathbf v^b]$, $\\mathbf u = "
                   f"[\\tau^b; \\mathbf g^n]$, and evaluate them at {ang}.{mats} *Answer:* `A_t`, "
                   "`C_t` (6x6, numbers)."),
            ("3d", "Augment the model with an accelerometer bias $\\dot{\\mathbf b} = "
                   "\\mathbf v_2$ in $\\mathbf z_2$. *Answer:* `A_t` (9x9 at the same point), "
                   "`observable` (YES/NO: is the augmented pair observable?)."),
            ("3e", "Without the model (27)–(28), propose a GES estimator of $\\mathbf p^n$, "
                   "$\\mathbf v^n$ from $\\mathbf z_1$ and $\\mathbf u_a^n$, with gains that give "
                   "each axis the error dynamics $s^2 + 2\\zeta\\omega s + \\omega^2$, "
                   f"$\\omega = {_g(p['omega_ins'])}$ rad/s, $\\zeta = {_g(p['zeta_ins'])}$. "
                   "*Answer:* `K1`, `K2` (3x3)."),
            ("3f", "Compare the estimators of 3c and 3e: concepts, advantages and disadvantages. "
                   "*(Graded by the teacher.)*"),
        ]
    return [
        ("4a", f"YES or NO: the roll and pitch periods of a ship (an Otter USV, payload 0 or "
               f"{_g(p['payload_4a'])} kg) depend on the sea state and load condition. "
               "*Answer:* `answer`."),
        ("4b", "YES or NO: rudders can be used in dynamic positioning even though lift and drag "
               "are zero at zero water speed. *Answer:* `answer`."),
        ("4c", "YES or NO: for the Nomoto model $\\psi = K/(s(Ts+1))(\\delta + d)$ with a "
               f"constant wind disturbance $d = {_g(p['d_deg_4c'])}^\\circ$, a PD heading "
               f"controller ($\\omega_n = {_g(p['omega_n_4c'])}$ rad/s) removes the steady-state "
               "error. *Answer:* `answer`."),
        ("4d", "YES or NO: the added-mass matrix is independent of the location of the "
               "coordinate system. *Answer:* `answer`."),
        ("4e", f"YES or NO: Coriolis forces can destabilise ships and underwater vehicles (a "
               f"torpedo hull at {_g(p['U_4e'])} m/s). *Answer:* `answer`."),
    ]


TITLES = {"1": "Problem 1 — Ship path-following control system",
          "2": "Problem 2 — UAV altitude control system",
          "3": "Problem 3 — Estimation and navigation",
          "4": "Problem 4 — YES/NO questions"}


def _bmatrix(A):
    rows = [" & ".join(f"{float(x):.4g}" for x in row) for row in A]
    return "\\begin{bmatrix} " + " \\\\ ".join(rows) + " \\end{bmatrix}"


def _points(q):
    return QUESTIONS[q][0] if q in QUESTIONS else MANUAL[q]


def render_markdown(seed, drawn, M=None, D=None):
    """The exam text of a variant (Markdown with LaTeX math in ``$...$``)."""
    lines = [f"# Exam — variant {seed}", "",
             "Your numbers are below; they differ from your neighbour's. Answer in the file "
             "`answers.json` (start from `answers-template.json`): each sub-question is an object "
             "of the named fields. Numbers are accepted within 2 %; matrices as nested lists "
             "(rows) whose entries may use the parameter names; expressions as text in the "
             "named symbols (`U*psi`, `-k1*z1 - theta*u`, `^` or `**` for powers).", ""]
    for n in sorted(drawn):
        lines += [f"## {TITLES[n]}", ""]
        for q, text in _texts(n, drawn[n], M, D):
            lines += [f"**{q}** ({_points(q)} points) {text}", ""]
    return "\n".join(lines)


def render_html(markdown_text, title):
    """The exam text as a standalone HTML page (markdown-it-py with its dollar-math plugin;
    math typeset by MathJax in the browser)."""
    from markdown_it import MarkdownIt
    from mdit_py_plugins.dollarmath import dollarmath_plugin

    def math(content, opts):   # MathJax's delimiters around the (escaped) TeX
        tex = html.escape(content)
        return f"\\[{tex}\\]" if opts.get("display_mode") else f"\\({tex}\\)"

    md = MarkdownIt("commonmark").use(dollarmath_plugin, renderer=math)
    body = md.render(markdown_text)
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n"
            "<script>window.MathJax = {tex: {inlineMath: [['\\\\(', '\\\\)']], "
            "displayMath: [['\\\\[', '\\\\]']]}};</script>\n"
            "<script async src=\"https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-chtml.js\">"
            "</script>\n</head>\n<body>\n" + body + "</body>\n</html>\n")


def answers_template(key):
    """An answers file to fill in: every question of the key with its fields set to null."""
    return {"variant": key["variant"],
            "answers": {q: {f: None for f in a} for q, a in key["answers"].items()}}


def write_variant(seed, out, problems=None, force=False):
    """Write variant ``seed`` into folder ``out``: exam.md, exam.html, key.json,
    answers-template.json. Refusals (seed, problems, a non-empty folder without ``force``) come
    before any work; the files are written whole (atomically).

    Returns the ``exam`` object of the contract: ``{"variant", "problems", "params", "files"}``.
    """
    import os

    from gnc_sym.io import prepare_out_dir, replace_tree, staging_dir

    seed = check_seed(seed)
    problems = check_problems(problems)
    prepare_out_dir(out, force=force, create=False)
    drawn, key = solve_variant(seed, problems)
    M = D = None
    if "3" in problems:
        from gnc_sym.derivations import problem3

        _, M, D = problem3.resolve(_solve_params("3", drawn["3"]))
    md = render_markdown(seed, drawn, M, D)
    page = render_html(md, f"Exam — variant {seed}")
    files = {"exam.md": md, "exam.html": page,
             "answers-template.json": json.dumps(answers_template(key), indent=1) + "\n",
             "key.json": json.dumps(key, indent=1) + "\n"}
    prepare_out_dir(out, force=force, create=False)
    # the folder is built beside DIR and moved in (as the report is), key.json last
    with staging_dir(out) as stage:
        for name, text in files.items():
            with open(os.path.join(stage, name), "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
        replace_tree(stage, out, last=("key.json",))
    written = [os.path.join(str(out), name) for name in files]
    return {"variant": seed, "problems": list(problems), "params": key["params"], "files": written}
