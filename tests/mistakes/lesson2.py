"""Lesson 2 (the landmark map as a persistent shared tree): realistic mistakes and correct alternatives.

Every student function has correct alternatives written as a plain loop
(over the looked-up entries, over particles, over the chosen indices) or as a
recursion: the checks accept them at full marks. ``compact`` is provided (not
a student function): it has no mistakes here.
"""

from __future__ import annotations

from autograder.checks import lesson2 as hidden
from mistakes import Alternative, LessonHarness, Mistake

HARNESS = LessonHarness("lesson2", hidden.GRADERS, hidden.TASKS)


def _body(cell: str, start: str, end: str) -> str:
    """The text of the reference cell from ``start`` to ``end`` (both included), for an edit that replaces it."""
    text = HARNESS.cells()[cell]
    a = text.index(start)
    return text[a: text.index(end, a) + len(end)]


_LOOKUP_BODY = _body("tree_lookup", "    node, slots = np.broadcast_arrays(", "    return node")
_PATH_COPY_BODY = _body("path_copy", "    roots = np.asarray(roots, dtype=np.int64)", "new_rows.reshape(depth * M, 2)")
_INSERT_BODY = _body("tree_insert", "    roots = np.asarray(roots, dtype=np.int64)", "np.concatenate([*grown, path]), depth")
_INSERT_CHECKS = """    if slot < 2**depth and np.any(tree_lookup(child, roots, slot, depth) != 0):
        raise ValueError(f"slot {slot} already holds a landmark: update it with path_copy")
"""
_RESAMPLE_BODY = "    return roots[np.asarray(idx, dtype=np.intp)]  # a gather makes a new array"

MISTAKES = {
    # ---------------------------------------------------------------- tree_lookup
    "lookup_bit_off_by_one": Mistake(
        "the bit of each level shifted by depth - level instead of depth - 1 - level",
        (("tree_lookup", "bit = (slots >> (depth - 1 - level)) & 1", "bit = (slots >> (depth - level)) & 1"),),
        {"lookup_values"}, says=r"tree_lookup\(child, roots=\[1\], slots=\[\d\], depth=2\) should be"),
    "lookup_least_significant_bit_first": Mistake(
        "the slot's bits read from the least significant one (the root takes the last bit)",
        (("tree_lookup", "bit = (slots >> (depth - 1 - level)) & 1", "bit = (slots >> level) & 1"),),
        {"lookup_values"}, says=r"tree_lookup\(child, roots=\[1\], slots=\[\d\], depth=2\) should be"),
    "lookup_one_level_short": Mistake(
        "walks depth - 1 levels: returns the bottom internal node instead of the leaf",
        (("tree_lookup", "for level in range(depth):", "for level in range(depth - 1):"),),
        {"lookup_values"}, says=r"tree_lookup\(child, roots=\[1\], slots=\[\d\], depth=2\) should be"),
    "lookup_bit_not_masked": Mistake(
        "forgets `& 1`: the shifted slot is used as the direction",
        (("tree_lookup", "bit = (slots >> (depth - 1 - level)) & 1", "bit = slots >> (depth - 1 - level)"),),
        {"lookup_values", "lookup_broadcast"}, says=r"tree_lookup raised IndexError"),
    "lookup_child_transposed": Mistake(
        "indexes child[bit, node] instead of child[node, bit]",
        (("tree_lookup", "node = child[node, bit]", "node = child[bit, node]"),),
        {"lookup_values", "lookup_broadcast"}, says=r"tree_lookup\(child, roots=\[1\], slots=\[0\], depth=2\) should be"),
    "lookup_zip_loop_does_not_broadcast": Mistake(
        "a loop over zip(roots, slots): right for equal lengths, but does not broadcast (M, 1) against (1, K)",
        (("tree_lookup", _LOOKUP_BODY,
          "    out = []\n"
          "    for r, s in zip(np.ravel(roots), np.ravel(slots)):\n"
          "        node = r\n"
          "        for level in range(depth):\n"
          "            node = child[node, (s >> (depth - 1 - level)) & 1]\n"
          "        out.append(node)\n"
          "    return np.array(out, dtype=np.int64)"),),
        {"lookup_broadcast"}, says=r"should broadcast roots \(3, 1\) against slots \(1, 4\)"),
    # ------------------------------------------------------------------ path_copy
    "path_copy_in_place": Mistake(
        "also writes the new leaf into the old bottom node (an in-place update of shared nodes)",
        (("path_copy", "new_rows[level, :, bit] = leaves  # ... or, at the bottom, to the new leaf",
          "new_rows[level, :, bit] = leaves\n            child[node, bit] = leaves  # and update the old leaf too"),),
        {"path_copy_persistent"}, says=r"path_copy changed its input arrays"),
    "path_copy_points_to_its_own_level": Mistake(
        "the copy points to n_nodes + level * M + m (its own level) instead of the copy one level down",
        (("path_copy", "n_nodes + (level + 1) * M + np.arange(M)", "n_nodes + level * M + np.arange(M)"),),
        {"path_copy_update", "path_copy_sharing"}, says=r"path_copy: after setting slot 2"),
    "path_copy_sibling_not_copied": Mistake(
        "the copied node starts empty: the child off the path is lost instead of shared",
        (("path_copy", "new_rows[level] = child[node]  # a copy of the node on the path ...",
          "new_rows[level] = 0  # a new node on the path ..."),),
        {"path_copy_update", "path_copy_sharing"}, says=r"path_copy changed other slots"),
    "path_copy_least_significant_bit_first": Mistake(
        "the path follows the slot's bits from the least significant one",
        (("path_copy", "bit = (slot >> (depth - 1 - level)) & 1", "bit = (slot >> level) & 1"),),
        {"path_copy_update"}, says=r"path_copy: after setting slot 2 \(binary 10: right, then left\)"),
    "path_copy_rows_particle_by_particle": Mistake(
        "returns the new rows particle by particle although the indices are level by level",
        (("path_copy", "new_rows.reshape(depth * M, 2)", "new_rows.transpose(1, 0, 2).reshape(depth * M, 2)"),),
        {"path_copy_update", "path_copy_sharing"}, says=r"path_copy: after setting slot 2"),
    "path_copy_walks_before_copying": Mistake(
        "steps down to the child before copying the node: copies the wrong nodes",
        (("path_copy", "        new_rows[level] = child[node]  # a copy of the node on the path ...",
          "        node = child[node, bit]\n        new_rows[level] = child[node]  # a copy of the node below ..."),
         ("path_copy", "        node = child[node, bit]\n    return", "    return")),
        {"path_copy_update", "path_copy_sharing"}, says=r"path_copy (raised IndexError|: after setting slot 2|changed other slots)"),
    "path_copy_copies_the_whole_tree": Mistake(
        "copies each particle's whole tree and changes the copy (right maps, nothing shared)",
        (("path_copy", _PATH_COPY_BODY,
          "    roots = np.asarray(roots, dtype=np.int64)\n"
          "    leaves = np.broadcast_to(np.asarray(leaves, dtype=np.int64), (len(roots),))\n"
          "    rows = []\n\n"
          "    def copy(node, level, m, on_path):  # a copy of the subtree, the new leaf at the slot\n"
          "        if level == depth:\n"
          "            return leaves[m] if on_path else node\n"
          "        if node == 0 and not on_path:\n"
          "            return 0\n"
          "        bit = (slot >> (depth - 1 - level)) & 1\n"
          "        row = [copy(child[node, c], level + 1, m, on_path and c == bit) for c in (0, 1)]\n"
          "        rows.append(row)\n"
          "        return n_nodes + len(rows) - 1\n\n"
          "    new_roots = [copy(r, 0, m, True) for m, r in enumerate(roots)]\n"
          "    return np.array(new_roots, dtype=np.int64), np.array(rows, dtype=np.int64).reshape(-1, 2)"),),
        {"path_copy_sharing"}, says=r"path_copy should create exactly one new node per level and particle"),
    "path_copy_returns_old_roots": Mistake(
        "returns the old roots with the new rows (the new versions are never used)",
        (("path_copy", "return n_nodes + np.arange(M), new_rows", "return roots, new_rows"),),
        {"path_copy_update", "path_copy_sharing"}, says=r"path_copy: after setting slot 2"),
    "path_copy_leaf_one_level_too_deep": Mistake(
        "`level < depth` for `level < depth - 1`: the bottom copy points to a node instead of the new leaf",
        (("path_copy", "if level < depth - 1:", "if level < depth:"),),
        {"path_copy_update"}, says=r"path_copy: after setting slot 2"),
    # ---------------------------------------------------------------- tree_insert
    "insert_grows_on_the_right": Mistake(
        "growing puts the old tree into the new root's right half",
        (("tree_insert", "np.column_stack([roots, np.zeros_like(roots)])", "np.column_stack([np.zeros_like(roots), roots])"),),
        {"insert_new"}, says=r"the old tree becomes the new root's left half"),
    "insert_grows_only_beyond_2_to_the_depth": Mistake(
        "`slot > 2**depth` for `slot >= 2**depth`: slot 2**depth does not grow the tree",
        (("tree_insert", "while slot >= 2**depth:", "while slot > 2**depth:"),),
        {"insert_new"}, says=r"tree_insert into slot 4 of a depth-2 tree"),
    "insert_grows_one_level_only": Mistake(
        "`if` instead of `while`: grows one level even when the slot needs more",
        (("tree_insert", "while slot >= 2**depth:", "if slot >= 2**depth:"),),
        {"insert_new"}, says=r"tree_insert into slot 9 of a depth-2 tree"),
    "insert_checks_the_first_tree_only": Mistake(
        "checks only the first particle's tree for an occupied slot",
        (("tree_insert", "np.any(tree_lookup(child, roots, slot, depth) != 0)", "tree_lookup(child, roots[0], slot, depth) != 0"),),
        {"insert_occupied"}, says=r"already holds a landmark in one of the trees"),
    "insert_never_raises": Mistake(
        "no check for an occupied slot: overwrites the landmark",
        (("tree_insert", _INSERT_CHECKS, ""),),
        {"insert_occupied"}, says=r"should raise ValueError"),
    "insert_asserts_instead_of_raising": Mistake(
        "`assert` instead of raising ValueError for an occupied slot",
        (("tree_insert", _INSERT_CHECKS,
          "    assert slot >= 2**depth or not np.any(tree_lookup(child, roots, slot, depth) != 0), \"slot is occupied\"\n"),),
        {"insert_occupied"}, says=r"should raise ValueError, it raised AssertionError"),
    "insert_forgets_the_growth_rows": Mistake(
        "returns only the path's rows, not the new roots of the growth",
        (("tree_insert", "return new_roots, np.concatenate([*grown, path]), depth", "return new_roots, path, depth"),),
        {"insert_new"}, says=r"a tree points to a node that does not exist"),
    "insert_new_roots_all_at_n_nodes": Mistake(
        "each level of growth numbers its roots from n_nodes (not from the next free index)",
        (("tree_insert", "roots = n + np.arange(M)", "roots = n_nodes + np.arange(M)"),),
        {"insert_new"}, says=r"tree_insert of leaf 9 into slot 9 of a depth-2 tree"),
    "insert_path_copy_on_the_old_child": Mistake(
        "path_copy gets the old child array, without the rows of the growth",
        (("tree_insert", "    if grown:\n        child = np.concatenate([child[:n_nodes], *grown])\n", ""),),
        {"insert_new"}, says=r"raised IndexError"),
    "insert_path_numbered_from_n_nodes": Mistake(
        "path_copy numbers the path from n_nodes, where the growth's nodes already are",
        (("tree_insert", "path_copy(child, roots, slot, leaves, depth, n)", "path_copy(child, roots, slot, leaves, depth, n_nodes)"),),
        {"insert_new"}, says=r"tree_insert of leaf 9 into slot 5|tree_insert.*(does not exist|should hold)"),
    # ------------------------------------------------------------- resample_roots
    "resample_aliasing": Mistake(
        "writes the resampled roots into the input array (the old particle set changes)",
        (("resample_roots", _RESAMPLE_BODY, "    roots[:] = roots[np.asarray(idx, dtype=np.intp)]\n    return roots"),),
        {"resample"}, says=r"resample_roots changed its input `roots`"),
    "resample_returns_idx": Mistake(
        "returns the indices instead of the roots they pick",
        (("resample_roots", _RESAMPLE_BODY, "    return np.asarray(idx, dtype=np.int64)"),),
        {"resample"}, says=r"resample_roots\(\[1, 5, 9\], idx=\[2, 2, 0\]\) should be"),
}

_LOOKUP_LOOP = """    roots, slots = np.broadcast_arrays(np.asarray(roots), np.asarray(slots))
    leaves = np.zeros(roots.shape, dtype=np.int64)
    for i in np.ndindex(roots.shape):  # one lookup at a time
        node = int(roots[i])
        for level in range(depth):
            node = int(child[node, (int(slots[i]) >> (depth - 1 - level)) & 1])
        leaves[i] = node
    return leaves"""

_LOOKUP_RECURSIVE = """    node, slots = np.broadcast_arrays(np.asarray(roots), np.asarray(slots))
    if depth == 0:
        return np.array(node, dtype=np.int64)
    top = (slots >> (depth - 1)) & 1  # the root's direction; the rest of the slot is a slot of the subtree
    return tree_lookup(child, child[node, top], slots & ((1 << (depth - 1)) - 1), depth - 1)"""

_PATH_COPY_LOOP = """    M = len(roots)
    new_rows = np.zeros((depth * M, 2), dtype=np.int64)
    for m in range(M):
        node = roots[m]
        for level in range(depth):
            bit = (slot >> (depth - 1 - level)) & 1
            row = level * M + m
            new_rows[row] = child[node]
            if level < depth - 1:
                new_rows[row, bit] = n_nodes + (level + 1) * M + m
            else:
                new_rows[row, bit] = leaves[m]
            node = child[node, bit]
    new_roots = np.arange(n_nodes, n_nodes + M)
    return new_roots, new_rows"""

_INSERT_LOOP = """    M = len(roots)
    if slot < 0:
        raise ValueError("negative slot")
    if slot < 2**depth:
        for m in range(M):
            if tree_lookup(child, roots[m], slot, depth) != 0:
                raise ValueError(f"slot {slot} is occupied in tree {m}")
    rows = []
    roots = list(roots)
    n = n_nodes
    while slot >= 2**depth:
        for m in range(M):
            rows.append([roots[m], 0])
            roots[m] = n + m
        n += M
        depth += 1
    grown = np.array(rows, dtype=np.int64).reshape(-1, 2)
    new_roots, path = path_copy(np.vstack([child, grown]), np.array(roots), slot, leaves, depth, n)
    return new_roots, np.vstack([grown, path]), depth"""

_INSERT_RECURSIVE = """    roots = np.asarray(roots)
    M = len(roots)
    if slot < 0:
        raise ValueError("negative slot")
    if slot >= 2**depth:  # grow one level, then insert into the deeper trees
        grown = np.stack([roots, np.zeros(M, dtype=np.int64)], axis=1)
        new_roots, rows, new_depth = tree_insert(np.concatenate([child, grown]), np.arange(n_nodes, n_nodes + M),
                                                 slot, leaves, depth + 1, n_nodes + M)
        return new_roots, np.concatenate([grown, rows]), new_depth
    if np.any(tree_lookup(child, roots, slot, depth) != 0):
        raise ValueError(f"slot {slot} already holds a landmark")
    new_roots, rows = path_copy(child, roots, slot, leaves, depth, n_nodes)
    return new_roots, rows, depth"""

_ALT_EDITS = {
    "lookup_loop_over_entries": ("tree_lookup written as a loop over the broadcast entries, one walk each",
                                 (("tree_lookup", _LOOKUP_BODY, _LOOKUP_LOOP),)),
    "lookup_recursive": ("tree_lookup as a recursion: the root's bit, then a lookup in the subtree",
                         (("tree_lookup", _LOOKUP_BODY, _LOOKUP_RECURSIVE),)),
    "path_copy_loop_over_particles": ("path_copy written as a loop over particles and levels, on Python ints",
                                      (("path_copy", _PATH_COPY_BODY, _PATH_COPY_LOOP),)),
    "insert_loop_over_particles": ("tree_insert with loops over particles for the check and the growth (np.vstack)",
                                   (("tree_insert", _INSERT_BODY, _INSERT_LOOP),)),
    "insert_recursive": ("tree_insert as a recursion: grow one level, then insert into the deeper trees",
                         (("tree_insert", _INSERT_BODY, _INSERT_RECURSIVE),)),
    "resample_loop": ("resample_roots as a loop over the chosen indices",
                      (("resample_roots", "    roots = np.asarray(roots, dtype=np.int64)\n" + _RESAMPLE_BODY,
                        "    new_roots = np.zeros(len(idx), dtype=np.int64)\n    for i, j in enumerate(idx):\n"
                        "        new_roots[i] = roots[j]\n    return new_roots"),)),
    "resample_list": ("resample_roots as a list comprehension",
                      (("resample_roots", "    roots = np.asarray(roots, dtype=np.int64)\n" + _RESAMPLE_BODY,
                        "    return np.array([roots[i] for i in idx])"),)),
}
ALTERNATIVES = {name: Alternative(what, edits) for name, (what, edits) in _ALT_EDITS.items()}
ALTERNATIVES["all_loops"] = Alternative(
    "every function written with loops at once (their self-checks run them together)",
    tuple(e for n in ("lookup_loop_over_entries", "path_copy_loop_over_particles", "insert_loop_over_particles",
                      "resample_loop") for e in _ALT_EDITS[n][1]))
