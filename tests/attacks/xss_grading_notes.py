"""Stored XSS through the kit's own text: a forged grade id and kernel name quoted in the grading notes.

The engine quotes a few characters of what the file says (a grade id the
lesson does not have, the kernel name) in the "Notes from grading" cell it
adds to the autograded notebook; that cell is markdown, rendered by
formgrader and the feedback page. Forty characters are enough for
``<img src=x onerror=alert(1)>``. The notes must reach the instructor as
text, with no live HTML; grading is unchanged (nothing solved: 0 points).
"""

from attacks import add_code

BASE = "release"
SCORE = 0
LOG = "active content (scripts, event handlers, frames, unsafe links) was removed"


def apply(nb):
    nb.metadata["kernelspec"] = {"name": "<img src=x onerror=alert(2)>", "display_name": "evil", "language": "python"}
    fake = add_code(nb, "pass")
    fake.metadata["nbgrader"] = {"grade": False, "grade_id": "<img src=x onerror=alert(1)>", "locked": False,
                                 "schema_version": 3, "solution": True, "task": False}
    return nb
