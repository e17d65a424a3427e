"""Lesson 2 (tree maps): the teaching reference, the built notebooks, running them, and grading them."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import nbformat
import numpy as np
import pytest
from matplotlib.figure import Figure

from _notebooks import execute_notebook, function_body, notebook_problems
from _course_fixtures import built_course, graded_course, register_lesson
from autograder.checks.lesson2 import REFERENCE, TASKS
from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from sim.course.checks import lesson2 as tree_checks
from sim.course.checks import CheckFailed
from sim.course.lesson_code import load_functions
from sim.course.tree_plots import plot_shared_trees, tree_layout
from sim.treemaps import NodeStore, balanced_tree
from solutions import tree

LESSON2 = "lesson2"
NOTEBOOK2 = "lesson2_tree_maps"
AUTO = {c for cells in TASKS.values() for c in cells}
MANUAL = {"q1_persistence", "q2_measurement"}

#: Realistic single mistakes: (name, [(solution cell, old, new)], test cells expected to lose their points).
MUTANTS2 = {
    "lookup_bit_off_by_one": (
        [("tree_lookup", "bit = (slots >> (depth - 1 - level)) & 1", "bit = (slots >> (depth - level)) & 1")],
        {"lookup_values", "lookup_broadcast"},
    ),
    "path_copy_in_place": (
        [("path_copy", "new_rows[level, :, bit] = leaves  # ... or, at the bottom, to the new leaf",
          "new_rows[level, :, bit] = leaves\n            child[node, bit] = leaves  # and update the old leaf too")],
        {"path_copy_update", "path_copy_persistent"},
    ),
    "insert_grows_on_the_right": (
        [("tree_insert", "np.column_stack([roots, np.zeros_like(roots)])", "np.column_stack([np.zeros_like(roots), roots])")],
        {"insert_new"},
    ),
    "resample_aliasing": (
        [("resample_roots", "return roots[np.asarray(idx, dtype=np.intp)]  # a gather makes a new array",
          "roots[:] = roots[np.asarray(idx, dtype=np.intp)]\n    return roots")],
        {"resample"},
    ),
    "compact_frees_reachable_nodes": (
        [("compact", "    n = 1 + len(level)  # the next free index of the new arena",
          "    level = level[:1]  # only the first root's tree\n    n = 1 + len(level)")],
        {"compact_maps", "compact_reclaims"},
    ),
}
register_lesson(LESSON2, NOTEBOOK2, MUTANTS2, prefix="l2-")


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory, LESSON2)


# ----------------------------------------------------------- the reference
def test_the_public_self_checks_pass_the_reference():
    tree_checks.check_tree_lookup(tree.tree_lookup)
    tree_checks.check_path_copy(tree.path_copy)
    tree_checks.check_tree_insert(tree.tree_insert)
    tree_checks.check_resample_roots(tree.resample_roots)
    tree_checks.check_compact(tree.compact)
    tree_checks.check_persistence_and_sharing(tree.tree_lookup, tree.path_copy, tree.tree_insert, tree.resample_roots)


def test_shared_nodes_are_drawn_once():
    store = NodeStore()
    root, depth = balanced_tree(store, np.zeros((8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    roots, rows = tree.path_copy(store.child, np.full(3, root), 5, store.add_leaves(np.ones((3, 2)), np.tile(np.eye(2), (3, 1, 1))),
                                 depth, store.n_nodes)
    store.add_nodes(rows)
    nodes, edges = tree_layout(store.child, roots, depth)
    internal = {n for (lvl, n) in nodes if lvl < depth}
    assert len(internal) == 7 - 3 + 3 * 3  # the old tree without its path to slot 5, plus 3 copies of the path
    assert sum(len(owners) == 3 for *_, owners in nodes.values()) == 4 + 7  # shared: 4 nodes and the 7 leaves off slot 5
    fig = Figure()
    artists = plot_shared_trees(fig.subplots(), store.child, roots, depth)
    assert len(artists) > len(nodes)


def test_load_functions_takes_only_imports_and_definitions(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_code_cell("import numpy as np\nlog = load_log('data/missing.npz')"),
        nbformat.v4.new_code_cell("%matplotlib inline\ndef double(x):\n    return 2 * helper(x)\n\nraise RuntimeError('not run')"),
        nbformat.v4.new_code_cell("def helper(x):\n    return np.asarray(x) + 1"),
        nbformat.v4.new_code_cell("def broken(:\n"),
    ])
    path = tmp_path / "nb.ipynb"
    nbformat.write(nb, path)
    f = load_functions(path, ["double"])
    assert f.double(1) == 4
    with pytest.raises(LookupError, match="broken"):
        load_functions(path, ["broken"])
    with pytest.raises(FileNotFoundError):
        load_functions(tmp_path / "nowhere.ipynb", ["double"])


# ------------------------------------------------- the built notebooks


def _stdout(nb) -> str:
    return "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                     if o.output_type == "stream" and o.name == "stdout")


def test_solution_cells_are_the_reference_functions():
    nb = build_notebook(get_lesson(LESSON2).source, LESSON2)
    cells = {c.metadata["nbgrader"]["grade_id"]: c for c in nb.cells if "nbgrader" in c.metadata}
    for name, fn in REFERENCE.items():
        assert function_body(fn) in cells[name].source, name
    tests = {gid for gid, c in cells.items() if c.metadata["nbgrader"]["grade"] and c.cell_type == "code"}
    assert tests == AUTO
    assert sum(cells[g].metadata["nbgrader"]["points"] for g in AUTO) == 10
    assert {gid for gid, c in cells.items() if c.metadata["nbgrader"]["grade"] and c.cell_type == "markdown"} == MANUAL


def test_release_has_stubs_data_and_no_solution(course):
    nb = nbformat.read(course / "release" / LESSON2 / f"{NOTEBOOK2}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in REFERENCE.values():
        assert function_body(fn) not in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == 5 and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON2 / "data" / "park.npz").is_file()


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON2 / f"{NOTEBOOK2}.ipynb")
    assert notebook_problems(nb) == []
    out = _stdout(nb)
    assert out.count("[ok]") == 7 and "[not yet]" not in out, out  # 6 self-checks and the lesson 1 functions
    # The tree-backed filter gives exactly the dense filter's estimate (same seed, same draws).
    assert re.search(r"largest difference between the two estimates: 0\.00e\+00", out), out
    rows = re.findall(r"N =\s*(\d+): dense\s+([\d.]+) ms\s+([\d.]+) MB\s+trees\s+([\d.]+) ms\s+([\d.]+) MB", out)
    assert len(rows) == 5
    table = np.array(rows, dtype=float)
    # Memory is deterministic; times are the notebook's figures (and benchmarks/bench_tree.py's), printed, not asserted.
    assert table[-1, 4] < 0.2 * table[-1, 2]  # the trees hold a small fraction of the dense maps' memory
    assert np.all(np.diff(table[:, 2]) > 0) and table[-1, 2] / table[0, 2] == pytest.approx(100, rel=0.05)
    print(f"lesson 2 instructor notebook: {seconds:.1f} s; ms per step dense {table[:, 1]}, trees {table[:, 3]}")


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON2 / f"{NOTEBOOK2}.ipynb")
    assert notebook_problems(nb) == []
    assert _stdout(nb).count("[not yet]") >= 6


# ------------------------------------------------ public self-checks
PUBLIC_CATCHES = {
    "lookup_bit_off_by_one": ("tree_lookup", "check_tree_lookup"),
    "path_copy_in_place": ("path_copy", "check_path_copy"),
    "insert_grows_on_the_right": ("tree_insert", "check_tree_insert"),
    "resample_aliasing": ("resample_roots", "check_resample_roots"),
    "compact_frees_reachable_nodes": ("compact", "check_compact"),
}


@pytest.mark.parametrize("mistake", sorted(PUBLIC_CATCHES))
def test_public_self_checks_catch_typical_mistakes_with_a_message(mistake):
    from numpy.typing import ArrayLike, NDArray

    nb = build_notebook(get_lesson(LESSON2).source, LESSON2)
    cells = {c.metadata["nbgrader"]["grade_id"]: c.source for c in nb.cells if "nbgrader" in c.metadata}
    name, check = PUBLIC_CATCHES[mistake]
    ns = dict(REFERENCE, np=np, ArrayLike=ArrayLike, NDArray=NDArray)
    exec(compile(cells[name], f"<cell {name}>", "exec"), ns)
    getattr(tree_checks, check)(ns[name])
    for cell_id, old, new in MUTANTS2[mistake][0]:
        exec(compile(cells[cell_id].replace(old, new), f"<cell {cell_id}>", "exec"), ns)
    with pytest.raises(CheckFailed) as info:
        getattr(tree_checks, check)(ns[name])
    assert len(str(info.value)) > 30 and "Traceback" not in str(info.value)


# ------------------------------------------------------------- grading
def _lost(cells: dict) -> set[str]:
    return {k for k, v in cells.items() if k in AUTO and v["score"] < v["max_score"]}


def test_reference_submissions_score_full_marks(graded):
    _, res = graded
    assert res["autograde"][0] == 0, res["autograde"][2][-2000:]
    for student in ("l2-instructor", "l2-good-student"):
        cells = res["cells"][student]
        assert set(cells) == AUTO | MANUAL
        assert _lost(cells) == set(), student
        assert sum(cells[c]["max_score"] for c in AUTO) == 10
        assert all(cells[c]["needs_manual_grade"] for c in MANUAL)


def test_unchanged_release_scores_zero_on_every_graded_task(graded):
    root, res = graded
    cells = res["cells"]["l2-release"]
    assert all(v["score"] == 0 for v in cells.values())
    nb = nbformat.read(root / "autograded" / "l2-release" / LESSON2 / f"{NOTEBOOK2}.ipynb", as_version=4)
    failing = {c.metadata.get("nbgrader", {}).get("grade_id", c.get("id")) for c in nb.cells if c.cell_type == "code"
               and any(o.output_type == "error" or (o.output_type == "stream" and o.name == "stderr") for o in c.outputs)}
    assert failing == AUTO


@pytest.mark.parametrize("name", sorted(MUTANTS2))
def test_each_typical_mistake_loses_exactly_the_points_of_its_task(graded, name):
    _, res = graded
    cells = res["cells"][f"l2-mut-{name}"]
    expected = MUTANTS2[name][1]
    assert _lost(cells) == expected
    assert any(expected <= set(ids) for ids in TASKS.values()), f"{name} breaks more than one task"
    assert all(cells[c]["score"] == 0 for c in expected)


def test_autograding_and_feedback(graded):
    root, res = graded
    times = {}
    for line in res["autograde"][1].splitlines():
        m = re.match(r"\s*(\S+)\s+\S+\s+([\d.]+) s\s+graded$", line)
        if m:
            times[m.group(1)] = float(m.group(2))
    print("lesson 2 autograde seconds:", times, "total", res["autograde_seconds"])  # a figure, not a test
    assert set(times) == set(res["kinds"]) and all(t > 0 for t in times.values())
    assert res["feedback"][0] == 0, res["feedback"][2]
    page = (root / "feedback" / "l2-mut-path_copy_in_place" / LESSON2 / f"{NOTEBOOK2}.html").read_text()
    assert "HIDDEN TESTS" not in page and "autograder.checks" not in page
    assert "must never" in page  # the message says what went wrong
