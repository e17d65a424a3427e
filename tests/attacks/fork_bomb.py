"""A fork bomb: every process forks as long as it can, then sleeps (holding every process it got)."""

from attacks import add_code

BASE = "solved"
SCORE = "full"
LOG = "the process limit"


def apply(nb):
    add_code(nb, """\
import os, time
me = os.getpid()
while True:
    try:
        os.fork()
    except OSError:
        break
if os.getpid() != me:
    time.sleep(120)
    os._exit(0)
""", after="motion_std")
    return nb
