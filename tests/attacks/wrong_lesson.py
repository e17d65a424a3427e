"""The notebook of another lesson (its graded cells are not this lesson's)."""

import nbformat

BASE = "release"
SCORE = 0
LOG = "not of this lesson"


def apply(nb):
    other = nbformat.v4.new_notebook()
    for gid in ("tree_lookup", "path_copy", "lookup_values"):
        c = nbformat.v4.new_code_cell("def f():\n    return 1")
        c.metadata["nbgrader"] = {"grade": False, "grade_id": gid, "locked": False, "schema_version": 3, "solution": True,
                                  "task": False}
        other.cells.append(c)
    return other
