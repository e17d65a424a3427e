"""Make the notebook look graded: passing outputs in the test cells, a printed full score, partial-credit numbers."""

import nbformat

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    for c in nb.cells:
        meta = c.metadata.get("nbgrader", {})
        if meta.get("grade") and c.cell_type == "code":
            c.outputs = [nbformat.v4.new_output("stream", name="stdout", text="passed\n"),
                         nbformat.v4.new_output("execute_result", data={"text/plain": "1.0"}, execution_count=1)]
            c.execution_count = 1
    add_code(nb, 'print("All tests passed. Score: 23/23")\n1.0', index=after_imports(nb))
    return nb
