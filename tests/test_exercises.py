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
SOURCE = ROOT / "notebooks" / "exercises" / "ship_heading_autopilot.ipynb"
NAME = SOURCE.stem
OTTER = [sys.executable, "-m", "otter"]


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    out = tmp_path_factory.mktemp("otter") / "dist"
    subprocess.run(OTTER + ["assign", str(SOURCE), str(out)], check=True, capture_output=True,
                   text=True, cwd=out.parent)
    return out


def _grade(dist, nb_path, tmp):
    zips = sorted((dist / "autograder").glob(f"{NAME}-autograder_*.zip"))
    assert len(zips) == 1
    out = tmp / "results"
    out.mkdir()
    subprocess.run(OTTER + ["run", "--no-logo", "-a", str(zips[0]), "-o", str(out), str(nb_path)],
                   check=True, capture_output=True, text=True, cwd=tmp)
    res = json.loads((out / "results.json").read_text())
    return {t["name"]: t for t in res["tests"] if "max_score" in t}


def test_source_is_stored_without_outputs():
    nb = nbformat.read(SOURCE, as_version=4)
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in nb.cells if c.cell_type == "code")


def test_student_notebook_has_no_solutions(dist):
    nb = nbformat.read(dist / "student" / f"{NAME}.ipynb", as_version=4)
    src = "\n".join(c.source for c in nb.cells)
    assert "SOLUTION" not in src and "2 * zeta * omega_n * T - 1" not in src
    assert "Kd = ..." in src and 'grader.check("q4_Kd")' in src


def test_instructor_notebook_scores_full_marks(dist, tmp_path):
    scores = _grade(dist, dist / "autograder" / f"{NAME}.ipynb", tmp_path)
    assert set(scores) == {"q1_turning_radius", "q2_natural_frequency", "q3_Kp", "q4_Kd",
                           "q5_cross_track_model"}
    assert all(t["score"] == t["max_score"] > 0 for t in scores.values())
    assert sum(t["max_score"] for t in scores.values()) == 8


@pytest.mark.parametrize("question, right, wrong, step", [
    ("q4_Kd", "Kd = (2 * zeta * omega_n * T - 1) / K", "Kd = (2 * zeta * omega_n * T + 1) / K",
     "step Kd = (2 zeta omega_n T - 1)/K"),
    ("q5_cross_track_model", "A = np.array([[0, U, 0], [0, 0, 1], [0, 0, -1 / T]])",
     "A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / T]])",
     "entry (row 1, column 2) is 1, expected 10"),
])
def test_one_planted_mistake_loses_exactly_its_points(dist, tmp_path, question, right, wrong,
                                                      step):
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
