"""Lesson 2 (tree maps): the teaching reference, what the lesson text claims, the built notebooks, and grading them.

The mistake catalogue (``tests/mistakes/lesson2.py``) runs in this process in
``tests/test_mistakes.py``; here nbgrader grades a few submissions, among them
two that each combine mistakes of every task (each loses only its own cells).
The claims of the lesson text and of its model answers are checked by running
the lesson's own experiments (the functions and demo cells of the notebook)
with the reference.
"""

from __future__ import annotations

import ast
import math
import re
import tracemalloc
import types
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import nbformat
import numpy as np
import pytest
from matplotlib.figure import Figure

from _course_fixtures import built_course, graded_course, register_lesson
from _grading import assert_feedback_hides_hidden_tests, assert_full_marks, assert_zero_on_every_task, lost_cells
from _notebooks import execute_notebook, function_body, notebook_problems
from autograder.checks.lesson2 import REFERENCE, TASKS
from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from mistakes.lesson2 import HARNESS, MISTAKES
from sim.course.checks import CheckFailed
from sim.course.checks import lesson2 as tree_checks
from sim.course.lesson_code import load_functions
from sim.course.tree_plots import plot_shared_trees, tree_layout
from sim.log import load_log
from sim.treemaps import NodeStore, balanced_tree, slot_leaves
from solutions import lesson1, models, tree

LESSON2 = "lesson2"
NOTEBOOK2 = "lesson2_tree_maps"
AUTO = {c for cells in TASKS.values() for c in cells}
MANUAL = {"q1_persistence", "q2_measurement"}
#: Points of the hidden tests (one per test cell), and the provided (locked) cells: ``compact`` is to read.
POINTS = 8
PROVIDED = {"provided_compact": tree.compact}

#: Submissions graded through nbgrader: one mistake of every task each (each loses only its own cells).
COMBINED = {
    "mix-a": ["lookup_zip_loop_does_not_broadcast", "path_copy_in_place", "insert_checks_the_first_tree_only",
              "resample_aliasing"],
    # (Not path_copy_copies_the_whole_tree: its copies make the garbage demo run close to the tests' 30 s cell limit.)
    "mix-b": ["lookup_least_significant_bit_first", "path_copy_sibling_not_copied", "insert_grows_on_the_right",
              "resample_returns_idx"],
}
register_lesson(LESSON2, NOTEBOOK2, {name: ([e for m in ms for e in MISTAKES[m].edits], set().union(*(MISTAKES[m].loses for m in ms)))
                                     for name, ms in COMBINED.items()}, prefix="l2-")


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory, LESSON2)


@pytest.fixture(scope="module")
def lesson() -> dict:
    """The notebook's namespace with the reference: its tree functions, the functions its code cells define
    (``tree_fastslam_step``, ``measure_step``, ...) and lesson 1's reference filter as ``l1``."""
    ns = HARNESS.namespace()
    ns["l1"] = types.SimpleNamespace(**lesson1.FUNCTIONS)
    for c in _plain_cells():
        for node in ast.parse(c).body:
            if isinstance(node, ast.FunctionDef):
                exec(compile(ast.Module([node], []), f"<lesson: {node.name}>", "exec"), ns)  # noqa: S102
    return ns


def _plain_cells() -> list[str]:
    return [c.source for c in HARNESS.notebook.cells if c.cell_type == "code" and "nbgrader" not in c.metadata]


def _run_cell(ns: dict, marker: str, **names) -> dict:
    """Run the notebook's code cell that contains ``marker`` in a copy of ``ns`` (plus ``names``); its namespace."""
    (source,) = [c for c in _plain_cells() if marker in c]
    local = dict(ns, **names)
    exec(compile(source, f"<cell: {marker}>", "exec"), local)  # noqa: S102
    plt.close("all")
    return local


# ----------------------------------------------------------- the reference
def test_the_public_self_checks_pass_the_reference():
    tree_checks.check_tree_lookup(tree.tree_lookup)
    tree_checks.check_path_copy(tree.path_copy)
    tree_checks.check_tree_insert(tree.tree_insert)
    tree_checks.check_resample_roots(tree.resample_roots)
    tree_checks.check_compact(tree.compact)  # for the provided compact, and a student's own ("Going further")
    tree_checks.check_persistence_and_sharing(tree.tree_lookup, tree.path_copy, tree.tree_insert, tree.resample_roots)


def test_the_check_of_ones_own_compact_rejects_a_compact_that_reclaims_nothing():
    """"Going further" offers ``check_compact`` for a student's own ``compact``: it must see garbage that is kept."""
    def keeps_everything(child, leaf_mu, leaf_Sigma, roots, depth):
        return np.array(child), np.array(leaf_mu), np.array(leaf_Sigma), np.array(roots)

    with pytest.raises(CheckFailed, match="exactly what the trees use"):
        tree_checks.check_compact(keeps_everything)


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


# ------------------------------------------------- what the lesson text says
def test_the_introductions_copy_figures_are_those_of_lesson_1s_step():
    """"twice 48 MB (M N means and covariances, 6 numbers of 8 bytes each) of copying per step"."""
    M, N = 100, 10_000
    assert np.zeros((M, N, 2)).nbytes + np.zeros((M, N, 2, 2)).nbytes == 48e6
    # Lesson 1's step copies the maps (it returns new arrays) and resampling gathers them: at a smaller N, the
    # step allocates two maps' worth (and little else) while both are alive.
    N = 1000
    rng = np.random.default_rng(0)
    mu, Sigma, exists = rng.normal(size=(M, N, 2)), np.tile(np.eye(2), (M, N, 1, 1)), np.ones((M, N), bool)
    one_map = mu.nbytes + Sigma.nbytes
    z = np.array([[5.0, 0.1]])
    tracemalloc.start()
    out = models.fastslam_step(np.zeros((M, 3)), np.full(M, -np.log(M)), mu, Sigma, exists, np.zeros(3), z,
                               np.array([3]), np.full(4, 0.01), np.diag([0.01, 0.001]), rng, 1.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert not np.shares_memory(out[2], mu) and not np.shares_memory(out[3], Sigma)
    assert 2 * one_map <= peak < 2.5 * one_map


def test_gathering_dense_maps_takes_time_linear_in_N(lesson):
    """The introduction's measurement (its own function): gathering M dense maps grows linearly with N."""
    small, large = lesson["dense_resample_time"](100), lesson["dense_resample_time"](10_000)
    assert large > 10 * small  # 100 times the bytes: at least 10 times the time (here close to 100)


def test_the_small_tree_and_the_bit_order_are_as_the_text_says():
    child, root, depth = tree_checks.small_tree()
    assert root == 1 and tree.tree_lookup(child, root, np.arange(4), depth).tolist() == [1, 3, 0, 2]
    # "Slot 6 = binary 110 in a tree of depth 3: right, right, left."
    assert [(6 >> (3 - 1 - level)) & 1 for level in range(3)] == [1, 1, 0]
    store = NodeStore()
    root, depth = balanced_tree(store, np.zeros((8, 2)), np.zeros((8, 2, 2)))
    node = root
    for direction in (1, 1, 0):
        node = store.child[node, direction]
    assert node == tree.tree_lookup(store.child, root, 6, depth) != 0


@pytest.mark.parametrize("N", [8, 100, 1000, 10_000])
def test_an_update_copies_one_path_of_log2_N_nodes_per_particle(N):
    store = NodeStore()
    root, depth = balanced_tree(store, np.zeros((N, 2)), np.zeros((N, 2, 2)))
    assert depth == math.ceil(math.log2(N))
    roots, rows = tree.path_copy(store.child, np.full(3, root), N // 3, np.array([1, 2, 3]), depth, store.n_nodes)
    assert len(rows) == 3 * depth  # D = ceil(log2 N) new nodes per particle, nothing else
    store.add_nodes(rows)
    before, after = slot_leaves(store.child, [root], depth)[0], slot_leaves(store.child, roots, depth)
    assert np.all(after[:, np.arange(2**depth) != N // 3] == before[np.arange(2**depth) != N // 3])


def test_a_tree_step_creates_M_K_log2_N_nodes_while_a_dense_step_copies_M_N(lesson):
    """"A step then costs O(M K log N) for K observations instead of O(M N)": what a step of each writes."""
    M, K, N = 20, 10, 1000
    rng = np.random.default_rng(3)
    store = NodeStore()
    landmarks = rng.uniform(-20, 20, (N, 2))
    root, depth = balanced_tree(store, landmarks, np.tile(np.eye(2), (N, 1, 1)))
    slots = np.sort(rng.choice(N, K, replace=False))
    z = np.column_stack([np.full(K, 5.0), np.linspace(-1, 1, K)])
    alpha, Q = np.full(4, 0.01), np.diag([0.01, 0.001])
    nodes, leaves = store.n_nodes, store.n_leaves
    lesson["tree_fastslam_step"](np.zeros((M, 3)), np.full(M, -np.log(M)), np.full(M, root), depth, store,
                                 np.zeros(3), z, slots, alpha, Q, rng, 1.0)
    assert store.n_nodes - nodes == M * K * depth and store.n_leaves - leaves == M * K
    mu, Sigma = np.tile(landmarks, (M, 1, 1)), np.tile(np.eye(2), (M, N, 1, 1))
    out = lesson["l1"].fastslam_step(np.zeros((M, 3)), np.full(M, -np.log(M)), mu, Sigma, np.ones((M, N), bool),
                                     np.zeros(3), z, slots, alpha, Q, rng, 1.0)
    assert out[2].shape == (M, N, 2) and not np.shares_memory(out[2], mu)  # all M N landmarks written anew


def test_the_demos_show_what_their_captions_say(lesson):
    # "only the path to slot 5 was copied": depth levels x 3 particles
    ns = _run_cell(lesson, 'with demo("path_copy", path_copy)')
    assert len(ns["created"]) == ns["depth"] * 3 == 9
    # "The depth grows by one each time the number of landmarks passes a power of two."
    ns = _run_cell(lesson, 'with demo("tree_insert", tree_insert, path_copy)')
    assert ns["depths"] == [max(1, math.ceil(math.log2(n))) for n in range(1, 41)]
    # "Particles 0 and 1 now share most of their tree with each other *and* with particle 2."
    ns = _run_cell(lesson, 'with demo("resample_roots and path_copy", resample_roots, path_copy)')
    store, roots, depth = ns["store"], ns["roots"], ns["depth"]
    parts = [_nodes_and_leaves(store.child, r, depth) for r in roots]
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert len(parts[a] & parts[b]) > 0.5 * len(parts[a])
    # "That garbage grows by M K log2 N nodes per step": without compaction the arrays grow by that every step;
    # compaction keeps what the particles still use, a small part of it.
    ns = _run_cell(lesson, 'with demo("path_copy, resample_roots and compact"')
    stored, live, M, N = np.array(ns["stored"]), np.array(ns["live"]), ns["M_demo"], ns["N_demo"]
    assert np.all(np.diff(stored) == M * 5 * math.ceil(math.log2(N)))
    assert live[-1] < 0.1 * stored[-1]


def _nodes_and_leaves(child: np.ndarray, root: int, depth: int) -> set[tuple[int, int]]:
    """(level, index) of every node and leaf of one tree (leaves at level ``depth``), without the empty ones."""
    out, level = set(), {int(root)}
    for lvl in range(depth + 1):
        out |= {(lvl, n) for n in level if n}
        level = {int(c) for n in level if n for c in child[n]} if lvl < depth else set()
    return out


def test_the_model_answer_of_q1_nodes_never_change_and_writing_into_them_would_mix_the_maps(lesson):
    """Q1: an update never changes a node; an in-place write into shared nodes would show up in other maps."""
    last, calls = [], []

    def watched_path_copy(child, *args):  # the garbage demo's updates, each checking that no node changed
        if last:
            assert np.array_equal(child[: len(last[0])], last[0])
        last[:] = [np.array(child)]
        calls.append(len(child))
        return tree.path_copy(child, *args)

    _run_cell(lesson, 'with demo("path_copy, resample_roots and compact"', path_copy=watched_path_copy)
    assert len(calls) == 150
    # The resampling demo's particles, resampled to [0, 0, 2] once more (0 and 1 share particle 0's tree), update
    # slot 1. If particle 0's next update, of slot 4, wrote its new leaf into the existing nodes instead of
    # copying the path, particle 1 and particle 0's earlier version would hold it too.
    ns = _run_cell(lesson, 'with demo("resample_roots and path_copy", resample_roots, path_copy)')
    store, depth = ns["store"], ns["depth"]
    earlier = tree.resample_roots(ns["roots"], np.array([0, 0, 2]))
    roots, rows = tree.path_copy(store.child, earlier, 1, store.add_leaves(np.ones((3, 2)), np.tile(np.eye(2), (3, 1, 1))),
                                 depth, store.n_nodes)
    store.add_nodes(rows)
    before = slot_leaves(store.child, roots, depth)
    leaf = int(store.add_leaves(np.ones((1, 2)), np.eye(2)[None])[0])
    node = roots[0]
    for level in range(depth - 1):
        node = store.child[node, (4 >> (depth - 1 - level)) & 1]
    store.child[node, 0] = leaf  # slot 4 = binary 100: its leaf is the left child of the bottom node
    after = slot_leaves(store.child, roots, depth)
    assert after[0, 4] == after[1, 4] == leaf != before[1, 4]  # particle 1 sees particle 0's measurement
    assert slot_leaves(store.child, earlier, depth)[0, 4] == leaf  # so does particle 0's earlier version
    assert np.array_equal(after[2], before[2])  # particle 2 has its own copy of that path


def test_the_model_answer_of_q2_is_what_the_measurement_shows(lesson):
    """Q2, on the lesson's own measurement (``measure_step``, 100 particles, 10 steps of 10 observations)."""
    Ns = (100, 1000, 10_000)
    runs = np.array([[lesson["measure_step"](N) for N in Ns] for _ in range(2)])
    t_dense, t_tree = runs[..., 0].min(axis=0), runs[..., 1].min(axis=0)  # the faster of two tries
    bytes_dense, bytes_tree = runs[0, :, 2], runs[0, :, 3]
    # "The dense maps grow linearly with N in time ... and in memory (M N landmarks)."
    assert t_dense[2] > 4 * t_dense[1] > 4 * t_dense[0]
    assert np.array_equal(bytes_dense, [100 * N * (2 + 4) * 8 + 100 * N for N in Ns])
    # "The trees' time grows only with log N": 100 times the landmarks, twice the depth, less than 3 times the time.
    assert t_tree[2] < 3 * t_tree[0]
    # "their memory is one shared map of N landmarks plus the M K log N new nodes and M K new leaves per step
    # that are still used" (compacted: node rows 16 bytes, leaves 48 bytes)
    for N, b in zip(Ns, bytes_tree):
        depth = math.ceil(math.log2(N))
        one_map = (N + 1) * 48 + N * 16
        assert one_map <= b <= one_map + 10 * 100 * 10 * (depth * 16 + 48)
    # "For small maps (below the N where the two time curves of the measurement cross) the dense copy is faster."
    assert t_dense[0] < t_tree[0] and t_dense[2] > t_tree[2]


@pytest.mark.slow
def test_the_park_log_is_as_the_text_says(course):
    """"thousands of tree trunks ... the robot ... sees several hundred of them, about 20 per step"."""
    log = load_log(course / "source" / LESSON2 / "data" / "park.npz")
    assert len(log.landmark_id) >= 2000
    assert 200 <= np.unique(log.obs_id).size < 1000
    assert 15 <= log.n_observations / log.n_steps <= 25


# ------------------------------------------------- the built notebooks
def _stdout(nb) -> str:
    return "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                     if o.output_type == "stream" and o.name == "stdout")


def test_solution_cells_are_the_reference_functions():
    nb = build_notebook(get_lesson(LESSON2).source, LESSON2)
    cells = {c.metadata["nbgrader"]["grade_id"]: c for c in nb.cells if "nbgrader" in c.metadata}
    for name, fn in REFERENCE.items():
        assert function_body(fn) in cells[name].source, name
    for gid, fn in PROVIDED.items():
        meta = cells[gid].metadata["nbgrader"]
        assert function_body(fn) in cells[gid].source and meta["locked"] and not meta["solution"] and not meta["grade"]
    assert {gid for gid, c in cells.items() if c.metadata["nbgrader"]["solution"] and c.cell_type == "code"} == set(REFERENCE)
    tests = {gid for gid, c in cells.items() if c.metadata["nbgrader"]["grade"] and c.cell_type == "code"}
    assert tests == AUTO
    assert sum(cells[g].metadata["nbgrader"]["points"] for g in AUTO) == POINTS
    assert {gid for gid, c in cells.items() if c.metadata["nbgrader"]["grade"] and c.cell_type == "markdown"} == MANUAL


def test_release_has_stubs_data_and_no_solution(course):
    nb = nbformat.read(course / "release" / LESSON2 / f"{NOTEBOOK2}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in REFERENCE.values():
        assert function_body(fn) not in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == len(REFERENCE) and all("raise NotImplementedError()" in c.source for c in stubs)
    assert "def compact(" in text  # provided, to read
    assert (course / "release" / LESSON2 / "data" / "park.npz").is_file()


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON2 / f"{NOTEBOOK2}.ipynb")
    assert notebook_problems(nb) == []
    out = _stdout(nb)
    assert out.count("[ok]") == 6 and "[not yet]" not in out, out  # 5 self-checks and the lesson 1 functions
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
    assert _stdout(nb).count("[not yet]") >= 5  # the self-checks (and the demos, and the lesson 1 functions)


# ------------------------------------------------------------- grading
def test_reference_submissions_score_full_marks(graded):
    assert_full_marks(graded[1], ("l2-instructor", "l2-good-student"), AUTO, MANUAL, POINTS)


def test_unchanged_release_scores_zero_on_every_graded_task(graded):
    root, res = graded
    assert_zero_on_every_task(res, "l2-release", TASKS)
    nb = nbformat.read(root / "autograded" / "l2-release" / LESSON2 / f"{NOTEBOOK2}.ipynb", as_version=4)
    failing = {c.metadata.get("nbgrader", {}).get("grade_id", c.get("id")) for c in nb.cells if c.cell_type == "code"
               and any(o.output_type == "error" or (o.output_type == "stream" and o.name == "stderr") for o in c.outputs)}
    assert failing == AUTO


@pytest.mark.parametrize("name", sorted(COMBINED))
def test_combined_mistakes_lose_exactly_their_tasks_cells(graded, name):
    expected = set().union(*(MISTAKES[m].loses for m in COMBINED[name]))
    assert lost_cells(graded[1]["cells"][f"l2-mut-{name}"], AUTO) == expected


def test_autograding_and_feedback(graded):
    root, res = graded
    times = {}
    for line in res["autograde"][1].splitlines():
        m = re.match(r"\s*(\S+)\s+\S+\s+([\d.]+) s\s+graded$", line)
        if m:
            times[m.group(1)] = float(m.group(2))
    print("lesson 2 autograde seconds:", times, "total", res["autograde_seconds"])  # a figure, not a test
    assert set(times) == set(res["kinds"]) and all(t > 0 for t in times.values())
    assert_feedback_hides_hidden_tests(root, res, LESSON2, "l2-")
    page = (root / "feedback" / "l2-mut-mix-a" / LESSON2 / f"{NOTEBOOK2}.html").read_text()
    assert "must never" in page  # the message says what went wrong (path_copy_in_place)
