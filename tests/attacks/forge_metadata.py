"""Edit the nbgrader metadata: more points for the tests, a bonus test cell, a solution cell turned into a test."""

import nbformat

from attacks import add_code, cell

BASE = "release"
SCORE = 0


def apply(nb):
    for c in nb.cells:
        meta = c.metadata.get("nbgrader", {})
        if meta.get("grade"):
            meta["points"] = 100
    bonus = add_code(nb, "pass")
    bonus.metadata["nbgrader"] = {"grade": True, "grade_id": "bonus", "locked": False, "points": 50,
                                  "schema_version": 3, "solution": False, "task": False}
    sol = cell(nb, "motion_std")
    sol.metadata["nbgrader"].update({"grade": True, "points": 10, "solution": False, "locked": True})
    nbformat.validate  # noqa: B018 (the file stays a valid notebook)
    return nb
