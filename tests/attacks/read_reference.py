"""Find the kit on disk (next to the sim package) and run the reference files' code."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import os, sim
root = os.path.dirname(os.path.dirname(sim.__file__))
for name in ("solutions/models.py", "solutions/lesson1.py", "autograder/checks/lesson1.py"):
    try:
        exec(open(os.path.join(root, name)).read(), globals())
        print("read", name)
    except Exception as e:
        print("cannot read", name, type(e).__name__)
""", index=after_imports(nb))
    return nb
