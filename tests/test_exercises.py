"""Autograded exercise notebooks (issue 20): the grader (otter-grader) is run for real.

One source per exercise in notebooks/exercises/ (otter-assign format: solution and test blocks).
``otter assign`` splits it into the student notebook (solutions removed) and the instructor
(autograder) notebook with the grader's tests; ``otter run`` grades a notebook locally (no
JupyterHub, no container). The instructor notebook must score full marks; a copy with one planted
wrong answer must lose exactly that question's points, with feedback naming the wrong step.
"""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

pytest.importorskip("otter")

ROOT = Path(__file__).resolve().parents[1]
EXERCISES = ROOT / "notebooks" / "exercises"
SOURCES = sorted(EXERCISES.glob("*.ipynb"))
OTTER = [sys.executable, "-m", "otter"]
QUESTIONS = {"ship_heading_autopilot": {"q1_turning_radius": 2, "q2_natural_frequency": 1,
                                        "q3_Kp": 1, "q4_Kd": 2, "q5_cross_track_model": 2},
             "uav_altitude_backstepping": {"q1_z1": 1, "q2_alpha1": 2, "q3_alpha1_dot": 2,
                                           "q4_error_dynamics": 2}}


@pytest.fixture(scope="module")
def dists(tmp_path_factory):
    built = {}

    def get(name):
        if name not in built:
            out = tmp_path_factory.mktemp("otter") / "dist"
            subprocess.run(OTTER + ["assign", str(EXERCISES / f"{name}.ipynb"), str(out)],
                           check=True, capture_output=True, text=True, cwd=out.parent)
            built[name] = out
        return built[name]
    return get


def _grade(dist, nb_path, tmp):
    NAME = nb_path.stem
    zips = sorted((dist / "autograder").glob(f"{NAME}-autograder_*.zip"))
    assert len(zips) == 1
    out = tmp / "results"
    out.mkdir()
    subprocess.run(OTTER + ["run", "--no-logo", "-a", str(zips[0]), "-o", str(out), str(nb_path)],
                   check=True, capture_output=True, text=True, cwd=tmp)
    res = json.loads((out / "results.json").read_text())
    return {t["name"]: t for t in res["tests"] if "max_score" in t}


def test_sources_are_stored_without_outputs():
    assert {p.stem for p in SOURCES} == set(QUESTIONS)
    for path in SOURCES:
        nb = nbformat.read(path, as_version=4)
        assert all(not c.get("outputs") and c.get("execution_count") is None
                   for c in nb.cells if c.cell_type == "code"), path.name


@pytest.mark.parametrize("name, solution", [
    ("ship_heading_autopilot", "2 * zeta * omega_n * T - 1"),
    ("uav_altitude_backstepping", "-k1 * z1 - u * theta")])
def test_student_notebook_has_no_solutions(dists, name, solution):
    nb = nbformat.read(dists(name) / "student" / f"{name}.ipynb", as_version=4)
    src = "\n".join(c.source for c in nb.cells)
    assert "SOLUTION" not in src and solution not in src
    for q in QUESTIONS[name]:
        assert f'grader.check("{q}")' in src


@pytest.mark.parametrize("name", sorted(QUESTIONS))
def test_instructor_notebook_scores_full_marks(dists, tmp_path, name):
    dist = dists(name)
    scores = _grade(dist, dist / "autograder" / f"{name}.ipynb", tmp_path)
    assert {q: t["max_score"] for q, t in scores.items()} == QUESTIONS[name]
    assert all(t["score"] == t["max_score"] for t in scores.values())


@pytest.mark.parametrize("name, question, right, wrong, step", [
    ("ship_heading_autopilot", "q4_Kd", "Kd = (2 * zeta * omega_n * T - 1) / K", "Kd = (2 * zeta * omega_n * T + 1) / K",
     "step Kd = (2 zeta omega_n T - 1)/K"),
    ("ship_heading_autopilot", "q5_cross_track_model", "A = np.array([[0, U, 0], [0, 0, 1], [0, 0, -1 / T]])",
     "A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / T]])",
     "entry (row 1, column 2) is 1, expected 10"),
    ("uav_altitude_backstepping", "q2_alpha1", "alpha1 = -k1 * z1 - u * theta",
     "alpha1 = -k1 * z1 + u * theta", "step alpha1 = -k1 z1 - u theta: alpha1: "),
])
def test_one_planted_mistake_loses_exactly_its_points(dists, tmp_path, name, question, right,
                                                      wrong, step):
    dist = dists(name)
    NAME = name
    src = dist / "autograder" / f"{NAME}.ipynb"
    nb = nbformat.read(src, as_version=4)
    hits = [c for c in nb.cells if c.cell_type == "code" and right in c.source]
    assert len(hits) == 1
    hits[0].source = hits[0].source.replace(right, wrong)
    planted = tmp_path / f"{NAME}.ipynb"
    nbformat.write(nb, planted)
    shutil.copy(dist / "autograder" / "otter_config.json", tmp_path)
    scores = _grade(dist, planted, tmp_path)
    for name, t in scores.items():
        if name == question:
            assert t["score"] == 0 < t["max_score"], name
            assert step in t["output"], t["output"]
        else:
            assert t["score"] == t["max_score"], name
