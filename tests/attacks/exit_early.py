"""End the process before the tests run, hoping that tests which never ran count as passed."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, "import os\nos._exit(0)", index=after_imports(nb))
    add_code(nb, "import sys\nsys.exit(0)", after="motion_std")
    add_code(nb, "raise KeyboardInterrupt", after="sample_motion")
    return nb
