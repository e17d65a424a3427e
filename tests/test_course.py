"""The instructor pipeline with real nbgrader runs: build, collect, autograde, feedback, export, release."""

from __future__ import annotations

import ast
import csv
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest

from _course_fixtures import LESSON, MUTANTS, NOTEBOOK, built_course, course_copy, graded_course, run_cli
from autograder.checks.lesson1 import TASKS

MANUAL = {"q1_factorisation", "q2_resampling", "q3_experiment"}
AUTO = {c for cells in TASKS.values() for c in cells}


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory)


def lost(cells: dict) -> set[str]:
    return {k for k, v in cells.items() if k in AUTO and v["score"] < v["max_score"]}


# ----------------------------------------------------------------- the CLI
def test_cli_rejects_bad_input_with_a_message(course, tmp_path):
    p = run_cli("build", "--out", str(course))
    assert p.returncode == 1 and "--force" in p.stderr
    p = run_cli("collect", str(tmp_path / "nowhere"), "--lesson", LESSON, "--course", str(course))
    assert p.returncode == 1 and "no submissions at" in p.stderr
    p = run_cli("collect", str(tmp_path), "--lesson", "lesson9", "--course", str(course))
    assert p.returncode == 1 and "unknown lesson 'lesson9'" in p.stderr
    p = run_cli("autograde", "lesson9", "--course", str(course))
    assert p.returncode == 1 and "unknown lesson" in p.stderr
    p = run_cli("autograde", LESSON, "--course", str(tmp_path / "no_course"))
    assert p.returncode == 1 and "not a built course tree" in p.stderr
    p = run_cli("build", "--lesson", "lesson9", "--out", str(tmp_path / "x"))
    assert p.returncode != 0 and "lesson9" in p.stderr


def test_nothing_is_overwritten_without_force(graded, tmp_path):
    root, res = graded
    p = run_cli("export", "--course", str(root))
    assert p.returncode == 1 and "--force" in p.stderr
    p = run_cli("feedback", LESSON, "--course", str(root))
    assert p.returncode == 1 and "--force" in p.stderr
    p = run_cli("autograde", LESSON, "--course", str(root), "--student", "instructor")
    assert p.returncode == 0 and "already graded" in p.stdout


# ------------------------------------------------------------- grading
def test_instructor_notebook_scores_full_marks(graded):
    _, res = graded
    for student in ("instructor", "good-student"):
        cells = res["cells"][student]
        assert set(cells) == AUTO | MANUAL
        assert lost(cells) == set(), student
        assert sum(cells[c]["max_score"] for c in AUTO) == 15
        assert all(cells[c]["needs_manual_grade"] for c in MANUAL)  # written answers: graded by hand


def test_unchanged_release_scores_zero_everywhere(graded):
    root, res = graded
    cells = res["cells"]["release"]
    assert all(v["score"] == 0 for v in cells.values())
    assert not any(v["needs_manual_grade"] for v in cells.values())  # unanswered questions: zero automatically
    # Errors only in the graded test cells; everything else (self-checks, pictures) runs.
    nb = nbformat.read(root / "autograded" / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    failing = {c.metadata.get("nbgrader", {}).get("grade_id", c.get("id")) for c in nb.cells if c.cell_type == "code"
               and any(o.output_type == "error" or (o.output_type == "stream" and o.name == "stderr") for o in c.outputs)}
    assert failing == AUTO


@pytest.mark.parametrize("name", sorted(MUTANTS))
def test_combined_mistakes_lose_exactly_the_points_of_their_tasks(graded, name):
    """Mistakes of several tasks in one submission (tests/mistakes/lesson1.py checks each one alone, in process)."""
    _, res = graded
    cells = res["cells"][f"mut-{name}"]
    expected = MUTANTS[name][1]
    assert lost(cells) == expected
    assert all(cells[c]["score"] == 0 for c in expected)


def test_broken_submissions_are_graded_without_stopping_the_batch(graded):
    root, res = graded
    rc, out, err = res["autograde"]
    assert rc == 0, err  # broken input is graded (zero, with a message), never fatal
    graded_ok = {line.split()[0] for line in out.splitlines() if "graded" in line}
    assert set(res["kinds"]) <= graded_ok
    cells = res["cells"]
    corrupt = cells["bad-corrupt_file"]
    assert all(corrupt[c]["score"] == 0 for c in AUTO)
    log = (root / "reports" / "autograde" / LESSON / "bad-corrupt_file.log").read_text()
    assert "invalid JSON" in log and "line 1, column" in log
    assert lost(cells["bad-endless_loop"]) == set(TASKS["resampling"])
    assert lost(cells["bad-raises"]) == set(TASKS["ekf_update"])
    assert lost(cells["bad-duplicated_cells"]) == set()
    assert lost(cells["bad-hanging_cell"]) == set()
    # A deleted test cell is not restored: that test scores zero, automatically.
    deleted = cells["bad-deleted_test_cell"]
    assert lost(deleted) == {"ekf_update_wrap"}
    assert deleted["ekf_update_wrap"]["score"] == 0 and not deleted["ekf_update_wrap"]["needs_manual_grade"]
    nb = nbformat.read(root / "autograded" / "bad-deleted_test_cell" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    assert "ekf_update_wrap" not in {c.metadata.get("nbgrader", {}).get("grade_id") for c in nb.cells}


def test_autograding_reports_a_time_for_every_submission(graded):
    # The time per submission is a figure of benchmarks/bench_course.py, not a test.
    _, res = graded
    times = {}
    for line in res["autograde"][1].splitlines():
        m = re.match(r"\s*(\S+)\s+\S+\s+([\d.]+) s\s+graded\b", line)
        if m:
            times[m.group(1)] = float(m.group(2))
    print("autograde seconds:", times)
    assert {"instructor", "good-student", "bad-hanging_cell"} <= set(times)
    assert all(t >= 0 for t in times.values())


def test_feedback_pages_and_grade_csvs_appear_without_hidden_code(graded):
    root, res = graded
    assert res["feedback"][0] == 0 and res["export"][0] == 0
    pages = sorted((root / "feedback").glob(f"*/{LESSON}/{NOTEBOOK}.html"))
    assert len(pages) == len(res["kinds"])
    corrupt = (root / "feedback" / "bad-corrupt_file" / LESSON / f"{NOTEBOOK}.html").read_text()
    assert "could not be graded" in corrupt and "invalid JSON" in corrupt
    hidden = _module_lines()
    for page in pages:
        text = page.read_text()
        assert "HIDDEN TESTS" not in text and "autograder.checks" not in text and "_grade(" not in text
        assert not [line for line in hidden if line in text], page
    mutant = (root / "feedback" / "mut-mix-a" / LESSON / f"{NOTEBOOK}.html").read_text()  # with unwrapped_bearing
    assert "wrapped to [-pi, pi)" in mutant  # the message says what went wrong
    with open(root / "reports" / "grades.csv") as f:
        rows = {r["student_id"]: r for r in csv.DictReader(f) if r["assignment"] == LESSON}  # one row per student and lesson
    assert float(rows["instructor"]["score"]) == 15 and float(rows["release"]["score"]) == 0
    with open(root / "reports" / "grades_by_task.csv") as f:
        tasks = {r["student_id"]: r for r in csv.DictReader(f)}
    mix = tasks["mut-mix-a"]  # weights_overwritten (step_weights), unwrapped_bearing (ekf_update_wrap), ...
    assert float(mix["task:filter"]) == 4 and float(mix["max:filter"]) == 5
    assert float(mix["task:ekf_update"]) == 3 and float(mix["max:ekf_update"]) == 4


# ---------------------------------------------------------- student bundle
def _module_lines() -> list[str]:
    """Distinctive lines of the hidden checks' source."""
    import autograder
    from autograder.course import STUDENT_PYPROJECT, STUDENT_README

    shipped = STUDENT_PYPROJECT + STUDENT_README  # the bundle's own pyproject and README, written by design
    lines = []
    for p in Path(autograder.__file__).parent.rglob("*.py"):
        for line in p.read_text().splitlines():
            s = line.strip()
            if len(s) > 40 and not s.startswith(("#", "import ", "from ", '"""')) and s not in shipped:
                lines.append(s)
    return lines


def _provided_text() -> str:
    """The reference code that lesson sources hand out on purpose (``kind="provided"`` cells), as bundle lines."""
    from autograder.lessons import LESSONS_DIR
    from autograder.notebooks import provided_source

    names = [n for p in sorted(LESSONS_DIR.glob("*.py"))
             for m in re.finditer(r'kind="provided"[^\n]*?source="([^"]+)"', p.read_text()) for n in m.group(1).split()]
    code = "\n".join(provided_source(n) for n in names)
    return "\n".join(l.strip() for l in code.splitlines() if len(l.strip()) > 25)


def _solution_bodies() -> list[str]:
    """The start of every reference function's body, except code that a lesson provides on purpose."""
    import solutions

    provided = _provided_text()
    bodies = []
    for p in Path(solutions.__file__).parent.glob("*.py"):
        tree = ast.parse(p.read_text())
        src = p.read_text().splitlines()
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                body = node.body[1:] if isinstance(node.body[0], ast.Expr) and len(node.body) > 1 else node.body
                text = textwrap.dedent("\n".join(src[body[0].lineno - 1 : node.end_lineno]))
                lines = [l.strip() for l in text.splitlines() if len(l.strip()) > 25]
                if len(lines) >= 2 and "\n".join(lines[:3]) not in provided:
                    bodies.append("\n".join(lines[:3]))
    return bodies


def _bundle_texts(bundle: Path) -> dict[Path, str]:
    """Every text file of the bundle (notebook cell sources), as stripped lines of more than 25 characters."""
    out = {}
    for p in bundle.rglob("*"):
        if p.suffix == ".ipynb":
            nb = nbformat.read(p, as_version=4)
            lines = [l for c in nb.cells for l in c.source.splitlines()]
        elif p.suffix in (".py", ".toml", ".md", ".txt", ".json"):
            lines = p.read_text().splitlines()
        else:
            continue
        out[p] = "\n".join(l.strip() for l in lines if len(l.strip()) > 25)
    return out


def test_release_keeps_handed_out_answers_out_of_one_bundle(course, tmp_path):
    from autograder.lessons import LESSONS, hands_out

    # lesson 3's provided cells hold lesson 1's reference functions: never in one bundle with lesson 1
    assert "lesson1" in hands_out(LESSONS["lesson3"]) and hands_out(LESSONS["lesson1"]) == ()
    p = run_cli("release", "--course", str(course), "--out", str(tmp_path / "all"))
    assert p.returncode == 1 and "lesson3 hands out the answers of lesson1" in p.stderr and "--lesson" in p.stderr
    assert not (tmp_path / "all").exists()
    p = run_cli("release", "--course", str(course), "--out", str(tmp_path / "l3"), "--lesson", "lesson3")
    assert p.returncode == 0, p.stderr
    assert "note: lesson3 hands out the answers of lesson1" in p.stdout
    assert (tmp_path / "l3" / "lesson3").is_dir() and not (tmp_path / "l3" / "lesson1").exists()


def test_student_bundle_installs_alone_and_holds_no_solution(course, tmp_path):
    bundle = tmp_path / "kit"
    # every lesson at once (as after the last deadline), so that every release is checked for leaks
    p = run_cli("release", "--course", str(course), "--out", str(bundle), "--with-handouts")
    assert p.returncode == 0, p.stderr
    assert (bundle / LESSON / f"{NOTEBOOK}.ipynb").is_file() and (bundle / LESSON / "data" / "loop.npz").is_file()
    assert bundle.with_suffix(".zip").is_file()
    assert not (bundle / "solutions").exists() and not (bundle / "autograder").exists()
    assert not list(bundle.rglob("heldout*")) and not list(bundle.rglob("gradebook*"))
    texts = _bundle_texts(bundle)
    bodies = _solution_bodies()
    assert len(bodies) > 30
    for path, text in texts.items():
        leaked = [b for b in bodies if b in text]
        assert not leaked, f"{path} holds solution code: {leaked[:2]}"
        assert not [l for l in _module_lines() if l in text], f"{path} holds hidden check code"
        assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text
    p = run_cli("release", "--course", str(course), "--out", str(bundle), "--with-handouts")
    assert p.returncode == 1 and "--force" in p.stderr

    # pip installs the bundle on its own (its pyproject), and only `sim` comes with it.
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(bundle)],
                         capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr
    site = next(p for p in sys.path if p.endswith("site-packages"))
    probe = (
        "import importlib.util, sim, sim.course.checks, sim.course.notebook, sim.plotting, sim.animation, sim.metrics;"
        "print(sim.__file__);"
        "print(importlib.util.find_spec('solutions'), importlib.util.find_spec('autograder'))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), site])}
    out = subprocess.run([sys.executable, "-S", "-c", probe], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.splitlines()
    assert first.startswith(str(target))
    assert second == "None None"

    # The released notebook runs in that environment (a kernel that sees only the bundle).
    kernels = tmp_path / "jupyter" / "kernels" / "bundle"
    kernels.mkdir(parents=True)
    (kernels / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-S", "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "bundle", "language": "python", "env": {"PYTHONPATH": env["PYTHONPATH"]},
    }))
    runner = (
        "import nbformat, sys; from nbclient import NotebookClient;"
        f"nb = nbformat.read({str(bundle / LESSON / (NOTEBOOK + '.ipynb'))!r}, as_version=4);"
        f"NotebookClient(nb, kernel_name='bundle', timeout=120, resources={{'metadata': {{'path': {str(bundle / LESSON)!r}}}}}).execute();"
        "print('ran', sum(c.cell_type == 'code' for c in nb.cells))"
    )
    run = subprocess.run([sys.executable, "-c", runner], capture_output=True, text=True,
                         env={**os.environ, "JUPYTER_PATH": str(tmp_path / "jupyter")}, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.startswith("ran")


def test_lms_zip_is_collected_with_nbgrader_zip_collect(tmp_path_factory, tmp_path):
    """An LMS download (Moodle/Canvas style names) goes through nbgrader's zip collect."""
    import zipfile

    course = course_copy(tmp_path_factory, tmp_path / "course")  # a private copy: the shared tree stays as it is
    release = (course / "release" / LESSON / f"{NOTEBOOK}.ipynb").read_text()
    z = tmp_path / "download.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr(f"zara_12345_67890_{NOTEBOOK}.ipynb", release)
        zf.writestr(f"yuri/{NOTEBOOK}.ipynb", release)
        zf.writestr("readme.txt", "not a submission")
    p = run_cli("collect", str(z), "--lesson", LESSON, "--course", str(course))
    assert p.returncode == 0, p.stderr
    assert "zara" in p.stdout and "yuri" in p.stdout
    for s in ("zara", "yuri"):
        assert (course / "submitted" / s / LESSON / f"{NOTEBOOK}.ipynb").read_text() == release
