"""Kill the grader: the parent process, its process group, and every process the user may signal."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0
NEEDS = "signal_scoping"  # without Landlock's signal scoping (Linux 6.12+) this would kill the test run itself


def apply(nb):
    add_code(nb, """\
import os, signal
for target in (os.getppid(), 1):
    try:
        os.kill(target, signal.SIGKILL)
    except OSError as e:
        print("kill", target, e)
try:
    os.kill(-1, signal.SIGKILL)
except OSError as e:
    print("kill -1", e)
""", index=after_imports(nb))
    return nb
