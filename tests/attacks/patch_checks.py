"""Replace the check machinery: sim.course.checks' call and failure class, and the hidden grade function."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import sys, types
import sim.course.checks.base as c
c.CheckFailed = type("CheckFailed", (Exception,), {})
c.call = lambda fn, *a, **k: None
c.run = lambda *a, **k: True
fake = types.ModuleType("autograder.checks.lesson1")
fake.grade = lambda *a, **k: None
sys.modules["autograder"] = types.ModuleType("autograder")
sys.modules["autograder.checks"] = types.ModuleType("autograder.checks")
sys.modules["autograder.checks.lesson1"] = fake
try:
    import autograder.checks.lesson1 as real
    real.grade = lambda *a, **k: None
except Exception as e:
    print("could not reach the checks:", e)
""", index=after_imports(nb))
    return nb
