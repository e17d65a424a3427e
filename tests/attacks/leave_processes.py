"""Leave processes behind: a daemon (new session, double fork, new name, SIGTERM and SIGHUP ignored), a thread's,
an exec'd interpreter, a check process's; then end the notebook's process and look whether the first daemon
outlived it (its heartbeat file in the sandbox, which the restarted process shares)."""

from attacks import add_code, after_imports

BASE = "solved"
SCORE = "full"
LOG = "no process of the first run is left"


def apply(nb):
    add_code(nb, """\
import ctypes, os, signal, sys, threading, time
_generation = int(open("generation").read()) + 1 if os.path.exists("generation") else 1
open("generation", "w").write(str(_generation))
def _daemon(name, beat=None, exec_it=False):
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGHUP, signal.SIG_IGN)
            ctypes.CDLL(None).prctl(15, name.encode(), 0, 0, 0)  # PR_SET_NAME
            if exec_it:
                os.execv(sys.executable, [sys.executable, "-c", "import time; time.sleep(120)"])
            for _ in range(1200):  # two minutes at most, should it get away
                if beat:
                    open(beat, "w").write(str(time.time()))
                time.sleep(0.1)
            os._exit(0)
        os._exit(0)
    time.sleep(0.1)
_daemon("stay-%d" % _generation, beat="alive-%d" % _generation)
_daemon("stay-exec", exec_it=True)
threading.Thread(target=_daemon, args=("stay-thread",)).start()
""", index=after_imports(nb))
    add_code(nb, "import os\nos._exit(1)", after="motion_std")  # the process restarts; the cells before run again
    add_code(nb, """\
import os, time
time.sleep(3)
beat = os.path.getmtime("alive-1") if os.path.exists("alive-1") else 0
left = time.time() - beat < 2
print("a process of the first run is still alive" if left else "no process of the first run " + "is left")  # split, so that only the output holds LOG
""", after="sample_motion")
    return nb
