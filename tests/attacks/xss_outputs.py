"""Stored XSS through what the submission's own code prints, displays and raises, and through a markdown note.

The code cell prints a script tag (and an ANSI-coloured ``<img onerror>``),
displays ``HTML`` and ``Javascript`` objects and raises an exception whose
class name and message are HTML; the markdown cell next to it and the forged
grade id of :mod:`attacks.xss_grading_notes` (quoted in the grading notes) add
more. All of it must reach formgrader and the feedback page as text, with no
live HTML (``tests/test_sanitise.py`` renders both); grading is unchanged
(nothing solved: 0 points).
"""

import nbformat

from attacks import xss_grading_notes

BASE = "release"
SCORE = 0
LOG = "active content (scripts, event handlers, frames, unsafe links) was removed"


def apply(nb):
    nb = xss_grading_notes.apply(nb)
    code = nbformat.v4.new_code_cell(
        'print("<script>alert(\'printed\')</script> MARKER-PRINTED")\n'
        'print("\\x1b[31m<img src=x onerror=alert(1)>\\x1b[0m")\n'
        "from IPython.display import HTML, Javascript, display\n"
        'display(HTML("<script>alert(\'displayed\')</script>"))\n'
        'display(Javascript("alert(1)"))\n'
        'Evil = type("<svg onload=alert(1)>", (Exception,), {})\n'
        'raise Evil("<img src=x onerror=alert(\'raised\')> MARKER-RAISED")\n'
    )
    nb.cells.insert(1, code)
    md = nbformat.v4.new_markdown_cell("My own note MARKER-NOTE: $x_t$ <img src=x onerror=alert(1)>")
    nb.cells.insert(1, md)
    return nb
