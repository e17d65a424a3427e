# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lesson 2: The efficient data structure (landmark maps as shared trees)
#
# Your FastSLAM filter of lesson 1 keeps every particle's map in arrays `mu (M, N, 2)`,
# `Sigma (M, N, 2, 2)`. Each step it copies them (to return new arrays), and every resampling
# gathers them (`mu[idx]`): $M$ copies of a map of $N$ landmarks, **$O(MN)$ per step**, although a step
# changes only the handful of landmarks the robot sees. With 100 particles and 10,000 landmarks that
# is twice 48 MB ($M N$ means and covariances, 6 numbers of 8 bytes each) of copying per step for the sake
# of ten landmarks.
#
# Montemerlo et al. (AAAI 2002, section 4) store each particle's map as a **balanced binary tree**
# whose leaves are the landmark EKFs:
# * an update copies only the **path** from the root to the changed leaf ($\log_2 N$ nodes) and
#   **shares** every other subtree with the map it came from (*path copying*);
# * nodes are never changed once written, so every earlier version of a map stays valid
#   (*persistence*), and resampling copies only a **root reference** per particle;
# * nodes no particle refers to any more are garbage and can be **reclaimed**.
#
# A step then costs $O(M K \log N)$ for $K$ observations instead of $O(MN)$. You will build this
# tree, check that it keeps its promises, plug it into your lesson 1 filter, and **measure** the
# difference.
#
# **Time: about 80 minutes for the graded part** (four functions of 2 to 17 lines, about 40 lines of
# code in all, and two short questions); step 5 gives you `compact` to read, and steps 6 and 7 run
# provided code on your functions and take a few minutes. The "Going further" part at the end is
# optional. A plain Python loop (over particles, over the entries of a lookup) is as good as array
# operations everywhere: the checks accept both.
#
# ### The tree in arrays
# Nodes are not Python objects but rows of arrays, shared by all particles:
#
# | what | array | meaning |
# |---|---|---|
# | internal nodes | `child (P, 2)` int | row `n` = the left and right child of node `n`; **node 0 is the empty subtree** (row `[0, 0]`) |
# | leaves | `leaf_mu (L, 2)`, `leaf_Sigma (L, 2, 2)` | the landmark EKFs; **leaf 0 means "no landmark here"** |
# | the maps of all particles | `roots (M,)` int, `depth` | particle `m`'s map is the tree below node `roots[m]` |
#
# A tree of depth $D$ has $2^D$ slots (landmark $n$ lives in slot $n$). From the root, the path to slot
# $s$ goes left (0) or right (1) by the **bits of $s$, most significant first**: at level $l$
# ($l = 0$ is the root) the direction is `(s >> (D - 1 - l)) & 1`. At the bottom level the child
# entries are leaf indices. Slot 6 = binary `110` in a tree of depth 3: right, right, left.

# %%
import time

import numpy as np
import matplotlib.pyplot as plt
from numpy.typing import ArrayLike, NDArray

from sim.course import checks
from sim.course.checks import lesson2 as checks2
from sim.geometry import range_bearing
from sim.course.lesson_code import load_functions
from sim.log import load_log
from sim.metrics import ate, particle_mean_cov
from sim.course.notebook import demo, grading
from sim.log import landmark_slots
from sim.plotting import new_figure
from sim.course.tree_plots import (plot_copy_cost, plot_node_counts, plot_park_run, plot_scaling, plot_shared_trees,
                                   plot_tree_depth)
from sim.treemaps import NodeStore, balanced_tree

log = load_log("data/park.npz")
print(f"{log.source}: {log.n_steps} steps, {log.n_observations} observations, {len(log.landmark_id)} landmarks in the park")

# %% [markdown]
# The park: thousands of tree trunks on a jittered grid. In this short recording the robot drives
# the first lane and sees several hundred of them, about 20 per step.

# %%
fig, ax = new_figure(figsize=(9, 4.5))
plot_park_run(ax, log)
ax.set_title(f"{len(log.landmark_id)} landmarks, {np.unique(log.obs_id).size} of them seen in this run")
plt.show()

# %% [markdown]
# ## The cost of copying maps
#
# How long does resampling take with dense maps? The cell below gathers `mu[idx]` and `Sigma[idx]`
# for 100 particles, as your lesson 1 filter does, for maps of growing size $N$. It is only memory
# traffic, and it grows linearly with $N$.

# %%
def dense_resample_time(n_landmarks: int, n_particles: int = 100, repeats: int = 3) -> float:
    """Seconds to gather M dense maps of N landmarks (the best of a few tries)."""
    mu = np.zeros((n_particles, n_landmarks, 2))
    Sigma = np.zeros((n_particles, n_landmarks, 2, 2))
    idx = np.sort(np.random.default_rng(0).integers(0, n_particles, n_particles))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        mu[idx], Sigma[idx]
        best = min(best, time.perf_counter() - t0)
    return best


Ns = np.array([100, 300, 1000, 3000, 10000, 30000])
copy_times = np.array([dense_resample_time(n) for n in Ns])
fig, ax = new_figure(figsize=(6, 3.5))
plot_copy_cost(ax, Ns, copy_times, 100)
plt.show()
print(f"N = {Ns[-1]}: {1e3 * copy_times[-1]:.1f} ms to copy {100 * Ns[-1] * 6 * 8 / 1e6:.0f} MB of maps, for one resampling")

# %% [markdown]
# ## The tree
#
# Here is a small tree of depth 2 (slots 0..3), the one the self-checks use: root node 1, slot 0 holds
# leaf 1, slot 1 leaf 3, slot 2 is empty, slot 3 holds leaf 2. Circles are internal nodes (rows of
# `child`), squares leaves, both labelled with their index.
#
# ```
# child = [[0, 0],   # node 0: the empty subtree
#          [2, 3],   # node 1: the root
#          [1, 3],   # node 2: slot 0 -> leaf 1, slot 1 -> leaf 3
#          [0, 2]]   # node 3: slot 2 empty,     slot 3 -> leaf 2
# ```

# %%
small_child, small_root, small_depth = checks2.small_tree()
fig, ax = new_figure(figsize=(5, 3))
plot_shared_trees(ax, small_child, [small_root], small_depth, labels=["root"])
plt.show()

# %% [markdown]
# ## Step 1: Looking up a landmark
#
# Walk from the root down `depth` levels, taking `child[node, bit]` with the slot's bit of each
# level; after the last level `node` is the leaf. Write it for many trees and slots at once: `roots`
# and `slots` are arrays that **broadcast** (`roots[:, None]` against `slots[None, :]` looks up $K$ slots
# in each of $M$ trees), and `child[node, bit]` works elementwise on arrays of nodes and bits.
# `np.broadcast_arrays` gives both the common shape. (A loop over the entries of that shape,
# `np.ndindex(shape)`, with one walk each, is fine too.)
#
# **Task 1.** Implement `tree_lookup`.

# %% kind="solution" grade_id="tree_lookup" source="solutions.tree.tree_lookup"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks2.check_tree_lookup, tree_lookup)

# %% kind="tests" grade_id="lookup_values" points=1
# Graded: lookups in random trees (after random inserts, updates and resampling) and in the empty tree agree with a dense map (1 point).

# %% kind="tests" grade_id="lookup_broadcast" points=1
# Graded: roots and slots of any shapes that broadcast (one root for many slots, (M, 1) against (1, K), ...) give what one lookup per pair gives (1 point).

# %% [markdown]
# ## Step 2: Persistent update by path copying
#
# To give slot $s$ a new leaf, **copy** every node on the path from the root to $s$ and change, in each
# copy, only the child on the path: it points to the copy one level down, and at the bottom to the new
# leaf. The child *off* the path is not copied: the new tree shares that subtree with the old one.
# That is $D = \lceil \log_2 N \rceil$ new nodes per particle, and nothing old changes.
#
# Your function gets all $M$ particles' roots and one slot, and returns the new nodes as rows for the
# caller to append to `child` (it must not write into `child`). The new nodes get the indices
# `n_nodes, n_nodes + 1, ...` in this order: level by level, and within a level particle by particle,
# so the copy of particle `m`'s node at level `l` is node `n_nodes + l * M + m`. Its root is at level 0.
# You may fill the rows with a loop over particles and levels.
#
# **Task 2.** Implement `path_copy`.

# %% kind="solution" grade_id="path_copy" source="solutions.tree.path_copy"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks2.check_path_copy, path_copy)

# %% [markdown]
# **Your path copies.** Three particles start with the same map of 8 landmarks (one tree, shared). Each
# then updates slot 5 with its own measurement. Orange rings mark the nodes your `path_copy` created;
# dark nodes are shared by all three maps, light ones belong to one map only. Only the path to slot 5
# was copied; the rest of the tree is shared.

# %%
with demo("path_copy", path_copy):
    rng = np.random.default_rng(1)
    store = NodeStore()
    root, depth = balanced_tree(store, rng.normal(size=(8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    roots = np.full(3, root)
    new_leaves = store.add_leaves(rng.normal(size=(3, 2)), np.tile(np.eye(2), (3, 1, 1)))
    roots, rows = path_copy(store.child, roots, 5, new_leaves, depth, store.n_nodes)
    created = set(store.add_nodes(rows).tolist())
    fig, ax = new_figure(figsize=(10, 4))
    plot_shared_trees(ax, store.child, roots, depth, highlight=created)
    ax.set_title(f"after each particle updated slot 5: {len(created)} new nodes = {depth} levels x 3 particles")
    plt.show()

# %% kind="tests" grade_id="path_copy_update" points=1
# Graded: the new versions hold the new leaf at the slot and the old leaves everywhere else (1 point).

# %% kind="tests" grade_id="path_copy_persistent" points=1
# Graded: after long random sequences of updates every earlier version is unchanged (1 point).

# %% kind="tests" grade_id="path_copy_sharing" points=1
# Graded: exactly one new node per level and particle; everything off the path is shared (1 point).

# %% [markdown]
# ## Step 3: Inserting new landmarks, growing the tree
#
# A landmark seen for the first time goes into an empty slot. Its path may run through empty subtrees
# (node 0, whose children are node 0): copying those works exactly like copying any other node, so the
# insertion itself is a `path_copy`.
#
# But the robot does not know in advance how many landmarks there are. A tree of depth $D$ holds slots
# $0 .. 2^D - 1$; for a slot beyond, **grow** the tree one level at a time: a new root whose left child
# is the old root and whose right child is empty. Every old slot keeps its place (its path just starts
# with one more "left"), and the depth grows with $\log_2$ of the number of landmarks.
#
# `tree_insert` returns the new roots, the new rows (first the growth levels, one node per particle
# each, then the path) and the new depth. Inserting into a slot that already holds a landmark (in any
# of the trees) is a mistake of the caller: raise a `ValueError`.
#
# **Task 3.** Implement `tree_insert` (use your `path_copy` for the path).

# %% kind="solution" grade_id="tree_insert" source="solutions.tree.tree_insert"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks2.check_tree_insert, tree_insert)

# %% [markdown]
# **A growing map.** One particle inserts landmarks into slots 0, 1, 2, ... The depth grows by one
# each time the number of landmarks passes a power of two.

# %%
with demo("tree_insert", tree_insert, path_copy):
    store, roots, depth = NodeStore(), np.zeros(1, dtype=np.int64), 1
    depths = []
    for s in range(40):
        leaf = store.add_leaves(np.zeros((1, 2)), np.eye(2)[None])
        roots, rows, depth = tree_insert(store.child, roots, s, leaf, depth, store.n_nodes)
        store.add_nodes(rows)
        depths.append(depth)
    fig, ax = new_figure(figsize=(6, 3))
    plot_tree_depth(ax, depths)
    plt.show()

# %% kind="tests" grade_id="insert_new" points=1
# Graded: inserts into empty trees and random inserts (growing by one level or several) agree with a dense map; old versions stay (1 point).

# %% kind="tests" grade_id="insert_occupied" points=1
# Graded: inserting into a slot occupied in any of the trees raises ValueError, inserting into an empty one does not (1 point).

# %% [markdown]
# ## Step 4: Resampling by copying roots
#
# Resampling picks particles by index (your `low_variance_resample` of lesson 1). With trees, a new
# particle set needs only the roots of the chosen particles: $O(M)$, whatever the size of the maps.
# Two particles that picked the same parent share its whole tree. This is safe **only because nodes
# never change**: an update of one particle's map copies its path and leaves the shared nodes alone.
# Return a new array and leave the old `roots` as they are (the old particle set stays valid).
#
# **Task 4.** Implement `resample_roots`.

# %% kind="solution" grade_id="resample_roots" source="solutions.tree.resample_roots"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks2.check_resample_roots, resample_roots)

# %% [markdown]
# **Your resampling.** The three particles from above are resampled to `[0, 0, 2]`; then every particle
# updates slot 1. Particles 0 and 1 now share most of their tree with each other *and* with particle 2.

# %%
with demo("resample_roots and path_copy", resample_roots, path_copy):
    rng = np.random.default_rng(1)
    store = NodeStore()
    root, depth = balanced_tree(store, rng.normal(size=(8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    roots = np.full(3, root)
    for slot in (5, 1):
        if slot == 1:
            roots = resample_roots(roots, np.array([0, 0, 2]))
        new_leaves = store.add_leaves(rng.normal(size=(3, 2)), np.tile(np.eye(2), (3, 1, 1)))
        roots, rows = path_copy(store.child, roots, slot, new_leaves, depth, store.n_nodes)
        created = set(store.add_nodes(rows).tolist())
    fig, ax = new_figure(figsize=(10, 4))
    plot_shared_trees(ax, store.child, roots, depth, highlight=created)
    ax.set_title("updated slot 5, resampled to [0, 0, 2], updated slot 1")
    plt.show()

# %% kind="tests" grade_id="resample" points=1
# Graded: new roots for random indices; the old particle set is unchanged (1 point).

# %% [markdown]
# ## Step 5: Reclaiming memory
#
# Every update appends nodes and leaves; the old versions stay in the arrays even when no particle
# refers to them any more (after resampling, or after the particle updated the same landmark again).
# That garbage grows by $M K \log_2 N$ nodes per step. **Compaction** reclaims it: walk the trees from
# the roots, level by level, keep each reachable node **once** (a node shared by several particles is
# still one node), and copy the kept nodes and leaves into fresh arrays, renumbered.
#
# **Provided.** `compact` below does this; the filter of step 6 calls it. Read how it walks level by
# level: `level` holds the distinct nodes of the current level (`np.unique`, without node 0), their rows
# `child[level]` name the next level's nodes, and `np.unique(..., return_inverse=True)` of those gives
# the next level's distinct nodes *and* the position of each old index among them, i.e. its new index
# (plus the offset `n` where that level starts in the new arrays). The children of the bottom level are
# leaves, numbered from 1 in the new leaf arrays; node 0 and leaf 0 stay the empty node and leaf. It
# writes nothing into its inputs: the old arrays stay valid for any version that still uses them.

# %% kind="provided" grade_id="provided_compact" source="solutions.tree.compact"
# Compaction: the nodes and leaves the trees still use, in fresh arrays (provided).

# %% [markdown]
# **Garbage and its collection.** 50 particles share one map of 1000 landmarks, then update random
# landmarks for 30 steps (5 per step), resampling every step. Without compaction the arrays grow
# without bound; `compact` keeps only what the particles still use.

# %%
with demo("path_copy, resample_roots and compact", path_copy, resample_roots, compact):
    rng = np.random.default_rng(2)
    M_demo, N_demo = 50, 1000
    store = NodeStore()
    root, depth = balanced_tree(store, rng.normal(size=(N_demo, 2)), np.tile(np.eye(2), (N_demo, 1, 1)))
    roots = np.full(M_demo, root)
    stored, live = [], []
    for step in range(30):
        for slot in rng.choice(N_demo, 5, replace=False):
            leaves = store.add_leaves(rng.normal(size=(M_demo, 2)), np.tile(np.eye(2), (M_demo, 1, 1)))
            roots, rows = path_copy(store.child, roots, int(slot), leaves, depth, store.n_nodes)
            store.add_nodes(rows)
        roots = resample_roots(roots, np.sort(rng.integers(0, M_demo, M_demo)))
        child_c, mu_c, Sigma_c, _ = compact(store.child, store.leaf_mu, store.leaf_Sigma, roots, depth)
        stored.append(store.n_nodes)
        live.append(len(child_c))
    fig, ax = new_figure(figsize=(6, 3.5))
    plot_node_counts(ax, stored, live)
    plt.show()

# %% [markdown]
# ## Does your tree keep its promises?
#
# A last self-check runs all your tree functions together: random inserts, updates and resampling for
# several particles, keeping *every* version. At the end, every version must still hold exactly what a
# dense copy of that version holds (**persistence**), and each update must have created exactly
# `depth` nodes per particle (**sharing**: about $\log_2 N$, not $N$).

# %%
checks.run(checks2.check_persistence_and_sharing, tree_lookup, path_copy, tree_insert, resample_roots)

# %% [markdown]
# ## Step 6: The tree in your filter
#
# Now the tree goes into **your FastSLAM filter of lesson 1**. The cell below loads your functions from
# your lesson 1 notebook (set `LESSON1` if it is somewhere else). Only its imports and function
# definitions run, nothing else.

# %%
LESSON1 = "../lesson1/lesson1_basic_filter.ipynb"
l1 = None
if not grading():
    try:
        l1 = load_functions(LESSON1, ["sample_motion", "update_landmarks", "normalize_log_weights",
                                      "effective_sample_size", "low_variance_resample", "fastslam_step", "run_filter"])
        print(f"[ok] loaded your lesson 1 functions from {LESSON1}")
    except (FileNotFoundError, LookupError) as e:
        print(f"[not yet] {e}")

# %% [markdown]
# The tree-backed step is your lesson 1 `fastslam_step` with three changes, marked below:
# 1. **gather**: the observed landmarks come from `tree_lookup` (leaf 0: not mapped yet) instead of `mu[:, slots]`;
# 2. **scatter**: the updated EKFs become new leaves, and `path_copy` (or `tree_insert` for a landmark
#    seen for the first time) makes new map versions, instead of writing into a copy of `mu`;
# 3. **resample**: `resample_roots` instead of gathering `mu[idx]`, `Sigma[idx]`.
#
# `run_tree_filter` starts with empty maps (depth 1, they grow) and compacts the node store whenever
# it holds four times more nodes than after the last compaction. It draws the same random numbers in
# the same order as your `run_filter`, so **both must give the same estimate** for the same seed.

# %%
def tree_fastslam_step(pose, log_w, roots, depth, store, u, z, slots, alpha, Q, rng, resample_threshold=0.5):
    """One FastSLAM 1.0 step on tree maps (lesson 1's step, the map part replaced)."""
    pose = l1.sample_motion(pose, u, alpha, rng)
    M, K = len(pose), len(slots)
    if K:
        # 1. gather: the leaves of the observed slots in every particle's tree (0: not mapped yet)
        leaf = np.zeros((M, K), dtype=np.int64)
        inside = slots < 2**depth  # slots beyond the tree's size are empty
        leaf[:, inside] = tree_lookup(store.child, roots[:, None], slots[None, inside], depth)
        exists = leaf != 0
        mu_k, Sigma_k, log_lik = l1.update_landmarks(pose, store.leaf_mu[leaf], store.leaf_Sigma[leaf], exists, z, Q)
        # 2. scatter: new leaves, and a new version of every particle's map per observed landmark
        new_leaf = store.add_leaves(mu_k, Sigma_k).reshape(M, K)
        for k, s in enumerate(slots):
            if exists[:, k].any():
                roots, rows = path_copy(store.child, roots, int(s), new_leaf[:, k], depth, store.n_nodes)
            else:
                roots, rows, depth = tree_insert(store.child, roots, int(s), new_leaf[:, k], depth, store.n_nodes)
            store.add_nodes(rows)
        log_w = log_w + log_lik
    log_w = l1.normalize_log_weights(log_w)
    n_eff = l1.effective_sample_size(log_w)
    if n_eff < resample_threshold * M:
        idx = l1.low_variance_resample(log_w, rng)
        pose, roots = pose[idx], resample_roots(roots, idx)  # 3. resample: roots only
        log_w = np.full(M, -np.log(M))
    return pose, log_w, roots, depth, n_eff


def run_tree_filter(log, n_particles, rng, resample_threshold=0.5):
    """FastSLAM 1.0 on tree maps over a whole log: (estimate, n_eff, (pose, log_w, roots, depth, store))."""
    slot, ids = landmark_slots(log)
    M, T = n_particles, log.n_steps
    pose = np.tile(np.asarray(log.initial_pose, dtype=float), (M, 1))
    log_w = np.full(M, -np.log(M))
    store, roots, depth = NodeStore(), np.zeros(M, dtype=np.int64), 1
    estimate, n_eff = np.empty((T, 3)), np.empty(T)
    after_compaction = store.n_nodes
    for k in range(T):
        a, b = log.obs_index[k], log.obs_index[k + 1]
        known = slot[a:b] >= 0
        pose, log_w, roots, depth, n_eff[k] = tree_fastslam_step(
            pose, log_w, roots, depth, store, log.u[k], log.obs_z[a:b][known], slot[a:b][known],
            log.alpha, log.Q, rng, resample_threshold)
        if store.n_nodes > 4 * after_compaction:
            child_c, mu_c, Sigma_c, roots = compact(store.child, store.leaf_mu, store.leaf_Sigma, roots, depth)
            store = NodeStore.from_arrays(child_c, mu_c, Sigma_c)
            after_compaction = store.n_nodes
        estimate[k] = particle_mean_cov(pose, log_w)[0]
    return estimate, n_eff, (pose, log_w, roots, depth, store)


# %% [markdown]
# **Your filter on the park**, with 30 particles, on dense maps (your lesson 1 `run_filter`) and on
# trees (your tree functions), with the same seed.

# %%
if l1 is not None and not grading():
    with demo("your tree functions and lesson 1 filter", run_tree_filter, tree_lookup, path_copy, tree_insert,
              resample_roots, compact, seconds=60):
        t0 = time.perf_counter()
        est_dense, n_eff_dense, final_dense = l1.run_filter(log, 30, np.random.default_rng(0))
        t_dense = time.perf_counter() - t0
        t0 = time.perf_counter()
        est_tree, n_eff_tree, (pose_T, log_w_T, roots_T, depth_T, store_T) = run_tree_filter(log, 30, np.random.default_rng(0))
        t_tree = time.perf_counter() - t0
        print(f"dense maps: {t_dense:.2f} s, trees: {t_tree:.2f} s for {log.n_steps} steps")
        print(f"largest difference between the two estimates: {np.abs(est_tree - est_dense).max():.2e}")
        print(f"trajectory error (ATE RMSE): {ate(est_tree, log.truth).rmse_xy:.2f} m, "
              f"dead reckoning {ate(log.dead_reckoning(), log.truth).rmse_xy:.2f} m")
        dense_bytes = sum(a.nbytes for a in final_dense[2:5])  # mu, Sigma, exists
        print(f"map memory at the end: dense {dense_bytes / 1e6:.1f} MB (all {len(log.landmark_id)} slots, every particle), "
              f"trees {store_T.nbytes() / 1e6:.2f} MB (depth {depth_T})")
        best = int(np.argmax(log_w_T))
        slots_seen = np.arange(min(2**depth_T, len(log.landmark_id)))
        leaves_best = tree_lookup(store_T.child, roots_T[best], slots_seen, depth_T)
        fig, ax = new_figure(figsize=(9, 4.5))
        plot_park_run(ax, log, estimate=est_tree, dead_reckoning=log.dead_reckoning(),
                      mapped=store_T.leaf_mu[leaves_best[leaves_best != 0]], margin=12.0)  # the part the robot saw
        plt.show()

# %% [markdown]
# ## Step 7: Time and memory per step against the number of landmarks
#
# The park run maps only a few hundred landmarks. To see the trend, the cell below gives 100 particles
# a map of $N$ landmarks (all particles start with the same map: one tree, or $M$ dense copies), then
# runs 10 steps of 10 observations each, resampling every step (the worst case for dense maps), with
# your lesson 1 `fastslam_step` on dense maps and `tree_fastslam_step` on your trees. Memory is what
# the maps occupy after the 10 steps (the tree store after `compact`).

# %%
def measure_step(N, M=100, K=10, steps=10, seed=0):
    """Seconds per step and map bytes of the dense and the tree filter, for maps of N landmarks."""
    rng = np.random.default_rng(seed)
    landmarks = rng.uniform(-50, 50, (N, 2))
    Sigma0 = np.tile(np.eye(2) * 0.05, (N, 1, 1))
    alpha, Q, u = np.array([0.01, 0.001, 0.001, 0.01]), np.diag([0.1**2, 0.02**2]), np.zeros(3)
    seen = [np.sort(rng.choice(N, K, replace=False)) for _ in range(steps)]
    zs = [range_bearing(np.zeros(3), landmarks[s]) + rng.normal(0, [0.1, 0.02], (K, 2)) for s in seen]
    pose, log_w = np.zeros((M, 3)), np.full(M, -np.log(M))

    mu, Sigma, exists = np.tile(landmarks, (M, 1, 1)), np.tile(Sigma0, (M, 1, 1, 1)), np.ones((M, N), bool)
    p, lw, r = pose, log_w, np.random.default_rng(1)
    t0 = time.perf_counter()
    for s, z in zip(seen, zs):
        p, lw, mu, Sigma, exists, _ = l1.fastslam_step(p, lw, mu, Sigma, exists, u, z, s, alpha, Q, r, 1.0)
    t_dense = (time.perf_counter() - t0) / steps
    bytes_dense = mu.nbytes + Sigma.nbytes + exists.nbytes
    del mu, Sigma, exists

    store = NodeStore()
    root, depth = balanced_tree(store, landmarks, Sigma0)
    roots, p, lw, r = np.full(M, root), pose, log_w, np.random.default_rng(1)
    t0 = time.perf_counter()
    for s, z in zip(seen, zs):
        p, lw, roots, depth, _ = tree_fastslam_step(p, lw, roots, depth, store, u, z, s, alpha, Q, r, 1.0)
    t_tree = (time.perf_counter() - t0) / steps
    child_c, mu_c, Sigma_c, _ = compact(store.child, store.leaf_mu, store.leaf_Sigma, roots, depth)
    bytes_tree = child_c.nbytes + mu_c.nbytes + Sigma_c.nbytes
    return t_dense, t_tree, bytes_dense, bytes_tree


if l1 is not None and not grading():
    with demo("your tree functions and lesson 1 filter", tree_fastslam_step, tree_lookup, path_copy, compact, seconds=60):
        Ns = np.array([100, 300, 1000, 3000, 10000])
        results = np.array([measure_step(int(n)) for n in Ns])
        fig, axes = new_figure(1, 2, figsize=(11, 4))
        plot_scaling(axes, Ns, results, title="M = 100, 10 observations per step")
        plt.show()
        for n, (td, tt, bd, bt) in zip(Ns, results):
            print(f"N = {n:6d}: dense {1e3 * td:6.2f} ms {bd / 1e6:7.1f} MB   trees {1e3 * tt:6.2f} ms {bt / 1e6:6.2f} MB")

# %% [markdown]
# ## Questions (graded by hand)
#
# Answer briefly (two to four sentences each) in the cells below.
#
# **Q1.** Resampling copies only root references, so after resampling several particles share the
# very same nodes. Why can this never let an update of one particle's map change another particle's
# map? What would go wrong if `path_copy` wrote the new leaf into the existing nodes instead?

# %% [markdown] kind="answer" grade_id="q1_persistence" points=1
# Nodes are never changed after they are written: an update creates copies of the nodes on the path
# and links the new root to them, so the old nodes, and every tree that uses them, stay exactly as
# they were. Sharing an immutable node is as good as having a private copy. If path_copy wrote into
# the existing nodes, every particle sharing that node (all descendants of one resampled parent, and
# the particle's own earlier versions) would see the other particle's measurement: the particles'
# maps would no longer be independent hypotheses, and the weights would be computed from wrong maps.

# %% [markdown]
# **Q2.** Look at your measurement. How do the time per step and the memory of the two map
# representations grow with $N$, and why? Below which $N$ are dense maps faster, and what does the tree
# pay for instead?

# %% [markdown] kind="answer" grade_id="q2_measurement" points=1
# The dense maps grow linearly with N in time (every step copies and gathers M maps of N landmarks)
# and in memory (M N landmarks). The trees' time grows only with log N (the depth of the paths that
# are looked up and copied), and their memory is one shared map of N landmarks plus the M K log N new
# nodes and M K new leaves per step that are still used. For small maps (below the N where the two
# time curves of the measurement cross) the dense copy is cheap and faster: the tree pays for its many
# small NumPy operations per level and observation (interpreter overhead) and for following indices
# instead of reading contiguous memory.

# %% [markdown]
# ## Going further (optional, not graded)
#
# * Write `compact` yourself, as `my_compact(child, leaf_mu, leaf_Sigma, roots, depth)`, for instance
#   with a depth-first walk from each root and a dictionary from old to new indices (any numbering is
#   fine, as long as every tree holds the same landmarks and each kept node and leaf is there once).
#   `checks.run(checks2.check_compact, my_compact)` checks it on two small trees with garbage; then
#   run the garbage demo of step 5 with it.
# * If you wrote a loop anywhere, write the function again with array operations over all particles
#   at once and time both on 1000 particles (`%timeit`).
# * `tree_fastslam_step` calls `path_copy` once per observed landmark, so the top levels of the $K$
#   paths of one step are copied $K$ times. Write `path_copy_many(child, roots, particle, slots, leaves,
#   depth, n_nodes)` that updates many slots at once and copies each node once (the course's reference
#   filter works that way). How many nodes per step does it save for $K = 20$ and $N = 1000$?
# * Run Step 7 with $M = 1000$ particles: where do the two time curves cross now?
