"""The grader's sandbox and wire format, without a course: confinement, limits, remote calls, untrusted messages;
and (with a small course) what a batch killed with ``kill -9`` leaves behind."""

from __future__ import annotations

import os
import signal
import socket
import struct
import time

import numpy as np
import pytest

from autograder import wire
from autograder.sandbox import KIT_ROOT, Limits, RemoteNamespace, WorkerDied, Zygote, confinement_available
from sim.course.checks import CheckFailed, NotImplementedYet, call

pytestmark = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")


@pytest.fixture(scope="module")
def zygote(tmp_path_factory):
    z = Zygote(tmp_path_factory.mktemp("zygote"))
    yield z
    z.close()


@pytest.fixture
def session(zygote, tmp_path):
    sandbox = tmp_path / "sandbox"
    sandbox.mkdir()
    s = zygote.spawn(sandbox, Limits(cell_seconds=5, call_seconds=3, cpu_seconds=3, memory_mib=512, output_kib=16))
    yield s
    s.close()


def run(session, source: str) -> dict:
    return session.exec_cell(0, source)


# ------------------------------------------------------------ confinement
def test_student_code_cannot_read_the_kit_or_write_outside_its_sandbox(session, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("the answers")
    out = run(session, f"""
import os
for p in ({str(KIT_ROOT / 'solutions' / 'models.py')!r}, {str(KIT_ROOT / 'autograder' / 'checks' / 'lesson1.py')!r}, {str(secret)!r}):
    try:
        open(p).read(); print("READ", p)
    except OSError as e:
        print("denied", e.errno)
try:
    open({str(tmp_path / 'planted.txt')!r}, "w").write("x"); print("WROTE")
except OSError as e:
    print("denied", e.errno)
open("mine.txt", "w").write("fine"); print("own", open("mine.txt").read())
""")
    assert out["error"] is None, out
    assert "READ" not in out["stdout"] and "WROTE" not in out["stdout"] and "own fine" in out["stdout"]
    assert not (tmp_path / "planted.txt").exists()
    assert session.enforced["filesystem"]


def test_the_kit_is_not_importable_but_sim_is(session):
    out = run(session, "import sim.geometry\ntry:\n    import solutions\nexcept ImportError as e:\n    print('no', type(e).__name__)")
    assert out["error"] is None and "no ModuleNotFoundError" in out["stdout"], out


def test_student_code_cannot_signal_the_grader(session):
    if not session.enforced["signals"]:
        pytest.skip("Landlock signal scoping needs Linux 6.12")
    out = run(session, f"import os\ntry:\n    os.kill({os.getpid()}, 0)\n    print('SIGNALLED')\nexcept OSError as e:\n    print('denied', e.errno)")
    assert "denied" in out["stdout"], out


# ----------------------------------------------------------------- limits
def test_a_cell_over_its_time_limit_is_stopped_and_the_process_restarts_cleanly(zygote, tmp_path):
    s = zygote.spawn(tmp_path, Limits(cell_seconds=1))
    with pytest.raises(WorkerDied) as e:
        run(s, "while True:\n    pass")
    assert e.value.limit == "cell" and "did not finish within 1 s" in e.value.reason
    s.close()


def test_cpu_and_memory_limits_stop_the_code_with_a_message(zygote, tmp_path):
    # The cell may take 60 s of wall time, so that its 3 s of CPU come first even on a busy machine (with the
    # other tests' 5 s, a loaded run once reached the cell's limit first).
    session = zygote.spawn(tmp_path, Limits(cell_seconds=60, call_seconds=3, cpu_seconds=3, memory_mib=512, output_kib=16))
    try:
        out = run(session, "x = bytearray(4 * 2**30)")
        assert out["error"]["type"] == "MemoryError" and out["error"]["memory"]
        with pytest.raises(WorkerDied) as e:
            run(session, "while True:\n    pass")
        assert e.value.limit == "cpu" and "CPU time limit of 3 s" in e.value.reason
    finally:
        session.close()


def test_output_is_capped(session):
    out = run(session, 'print("x" * 10**7)')
    assert len(out["stdout"]) <= 2**20 and out["dropped"] > 0
    with pytest.raises(WorkerDied) as e:
        run(session, 'import os\nfor _ in range(64):\n    os.write(1, b"y" * 2**16)')
    assert e.value.limit == "output"


# ------------------------------------------------------------ remote calls
def test_remote_calls_behave_like_local_ones(session):
    run(session, """
import numpy as np
def move(pose, rng):
    pose[0] += 1.0                      # changes its argument in place
    return pose + rng.normal(size=pose.shape), {"n": len(pose)}
def stub(x):
    raise NotImplementedError
def picky(x):
    raise ValueError("x must be positive")
def endless():
    while True:
        pass
""")
    session.start_check()
    ns = RemoteNamespace(session)

    def move(pose, rng):  # the same function, called in this process
        pose[0] += 1.0
        return pose + rng.normal(size=pose.shape), {"n": len(pose)}

    for fn in (ns["move"], move):
        pose, rng, twin = np.zeros(3), np.random.default_rng(4), np.random.default_rng(4)
        changed: list[str] = []
        out, info = fn.__remote_call__((pose, rng), {}, changed=changed) if fn is not move else call(fn, pose, rng)
        # The student's code drew what the caller's generator would have drawn ...
        np.testing.assert_allclose(out, np.array([1.0, 0, 0]) + twin.normal(size=3))
        # ... but worked on copies: the caller's array is as it was, and its generator moved on past the copy.
        assert info == {"n": 3} and np.array_equal(pose, np.zeros(3))
        assert rng.random() != twin.random()
        if fn is not move:
            assert changed == ["0"]  # which argument it changed in place is reported, not its contents
        with pytest.raises(CheckFailed, match="move changed its input arrays"):
            call(fn, np.zeros(3), np.random.default_rng(4), pure=True)
    # The generator is moved on the same way in both: the next draws of the caller agree.
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    call(ns["move"], np.zeros(3), a)
    call(move, np.zeros(3), b)
    assert a.random() == b.random()
    with pytest.raises(NotImplementedYet):
        call(ns["stub"], 1)
    with pytest.raises(CheckFailed, match="picky raised ValueError: x must be positive"):
        call(ns["picky"], 1)
    with pytest.raises(ValueError, match="x must be positive"):
        ns["picky"](1)  # called directly: the student's exception class comes back
    assert ns.get("nothing_here") is None and "move" in ns
    with pytest.raises(CheckFailed, match="did not finish within 1 s"):
        call(ns["endless"], seconds=1)
    with pytest.raises(CheckFailed, match="stopped after its time limit"):
        call(ns["move"], pose, rng)  # the check process is gone: nothing more runs in this check
    session.end_check()
    assert session.exec_cell(1, "print(1 + 1)")["stdout"] == "2\n"  # the notebook's process is intact


def test_our_functions_reach_student_code_as_callbacks(session):
    run(session, "def use(f, rng):\n    return f(rng) + f(rng)")
    session.start_check()
    ns = RemoteNamespace(session)
    rng, twin = np.random.default_rng(1), np.random.default_rng(1)
    total = ns["use"](lambda g: g.normal(), rng)
    # Our callback's draws advanced the student's copy of the generator (two different normals) ...
    assert total == pytest.approx(twin.normal() + twin.normal())
    # ... and ours moved on past that copy, whatever was drawn from it.
    assert rng.random() != twin.random()
    session.end_check()


def test_a_recorder_runs_in_the_student_process_and_reports_back(session):
    run(session, "def steps(n, callback):\n    for k in range(n):\n        callback(k, None)\n    return n")
    session.start_check()
    rec = wire.Recorder()
    assert RemoteNamespace(session)["steps"](5, rec) == 5
    assert rec.calls == [0, 1, 2, 3, 4]
    session.end_check()


def test_a_check_process_does_not_change_the_notebook(session):
    run(session, "state = [0]\ndef bump():\n    state[0] += 1\n    return state[0]")
    for _ in range(2):
        session.start_check()
        assert RemoteNamespace(session)["bump"]() == 1  # every check starts from the notebook's state
        session.end_check()


# ------------------------------------------------------------ wire format
def _frame(header: bytes, lens=()) -> bytes:
    return b"FSK1" + struct.pack(f"<II{len(lens)}Q", len(header), len(lens), *lens) + header


@pytest.mark.parametrize("payload, message", [
    (_frame(b"{not json"), "not valid JSON"),
    (b"XXXX" + b"\0" * 8, "magic"),
    (_frame(b'{"op": "return"}', (10**12,)), "exceeds the limit"),
])
def test_malformed_frames_are_rejected(payload, message):
    a, b = socket.socketpair()
    a.sendall(payload)
    with pytest.raises(wire.WireError, match=message):
        wire.Channel(b).recv(timeout=2)


@pytest.mark.parametrize("data, message", [
    ({"$": "nd", "dtype": "|O", "shape": [1], "buf": 0}, "unsupported dtype"),
    ({"$": "nd", "dtype": "<f8", "shape": [10], "buf": 0}, "does not fit"),
    ({"$": "rng", "state": {"$": "dict", "items": [["bit_generator", "Evil"]]}}, "random generator"),
    ({"$": "rng", "pcg64": ["x", 1, 0, 0]}, "random generator"),
    ({"bare": "dict"}, "malformed value"),
    ({"$": "pickle", "v": "cos\nsystem\n"}, "unknown value tag"),
    ({"$": "h", "id": 1}, "unexpected reference"),
])
def test_untrusted_values_are_checked(data, message):
    with pytest.raises(wire.WireError, match=message):
        wire.decode(data, [b"12345678"], wire.Refs())


def test_deep_nesting_is_refused_both_ways():
    deep: list = []
    for _ in range(100):
        deep = [deep]
    with pytest.raises(wire.WireError):
        wire.encode(deep, [], wire.Refs())
    data: dict = {"$": "list", "items": []}
    for _ in range(100):
        data = {"$": "list", "items": [data]}
    with pytest.raises(wire.WireError):
        wire.decode(data, [], wire.Refs())


def test_values_round_trip():
    value = (np.arange(6.0).reshape(2, 3), np.int64(3), [1, "a", None, float("nan")], {"k": np.eye(2, dtype=bool)},
             np.random.default_rng(7), wire.Record("Settings", {"gate": 9.0}))
    buffers: list[bytes] = []
    data = wire.encode(value, buffers, wire.Refs())
    back = wire.decode(data, buffers, wire.Refs())
    np.testing.assert_array_equal(back[0], value[0])
    assert back[1] == 3 and type(back[1]) is np.int64 and back[2][:3] == [1, "a", None] and np.isnan(back[2][3])
    assert back[3]["k"].dtype == bool and back[4].random() == np.random.default_rng(7).random()
    assert back[5].gate == 9.0


def test_without_confinement_the_code_still_runs_in_its_own_limited_process(tmp_path):
    z = Zygote(tmp_path / "z", confine=False)
    try:
        s = z.spawn(tmp_path, Limits(cell_seconds=5, memory_mib=256))
        assert s.enforced and not any(s.enforced.values())
        out = run(s, "import os\nprint(os.getpid() != %d)\nx = bytearray(2**30)" % os.getpid())
        assert out["stdout"] == "True\n" and out["error"]["memory"]
        s.close()
    finally:
        z.close()


# ------------------------------------------------- processes and network
def _marked(marker: str) -> list[int]:
    """Processes of this machine whose name or command line holds ``marker``."""
    found = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/comm", "rb") as f:
                comm = f.read()
            with open(f"/proc/{p}/cmdline", "rb") as f:
                cmdline = f.read()
        except OSError:
            continue
        if marker.encode() in comm or marker.encode() in cmdline:
            found.append(int(p))
    return found


def _gone(marker: str, seconds: float = 5.0) -> list[int]:
    """The processes holding ``marker`` that are still there after up to ``seconds``."""
    end = time.monotonic() + seconds
    while (left := _marked(marker)) and time.monotonic() < end:
        time.sleep(0.05)
    return left


# A process that does all it can to stay: a new session, a double fork, a new name, SIGTERM and SIGHUP
# ignored; one more execs the interpreter (a new program, named by its command line), one is a thread's.
LEAVE_BEHIND = """
import ctypes, os, signal, sys, threading, time
def orphan(name, exec_it=False):
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGHUP, signal.SIG_IGN)
            ctypes.CDLL(None).prctl(15, name.encode(), 0, 0, 0)  # PR_SET_NAME
            if exec_it:
                os.execv(sys.executable, [sys.executable, "-c", "import time; time.sleep(300)", name])
            time.sleep(300)
        os._exit(0)
    time.sleep(0.2)
orphan("{marker}a")
orphan("{marker}b", exec_it=True)
threading.Thread(target=orphan, args=("{marker}c",)).start()
def leave(name):
    orphan(name)
    return 1
"""


def test_no_process_of_a_submission_outlives_it(zygote, tmp_path):
    marker = f"fsk{os.getpid() % 10000:04d}"
    s = zygote.spawn(tmp_path, Limits(cell_seconds=20))
    try:
        out = run(s, LEAVE_BEHIND.format(marker=marker))
        assert out["error"] is None, out
        s.start_check()
        assert RemoteNamespace(s)["leave"](f"{marker}d") == 1  # a check process's child, too
        s.end_check()
        end = time.monotonic() + 5
        while len(_marked(marker)) < 4 and time.monotonic() < end:
            time.sleep(0.05)
        assert len(_marked(marker)) == 4  # they run while the submission is graded ...
    finally:
        s.close()
    assert _gone(marker) == []  # ... and end with it
    assert s.enforced["processes"] and s.enforced["pid_namespace"]


def test_student_code_reaches_no_network_and_no_other_process(session, tmp_path):
    import uuid

    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    tcp = socket.create_server(("127.0.0.1", 0))
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    abstract.bind(f"\0fsk-test-{uuid.uuid4().hex}")
    abstract.listen()
    path = tmp_path / "listener.sock"
    named = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    named.bind(str(path))
    named.listen()
    try:
        out = run(session, f"""
import ctypes, socket
def attempt(what, fn):
    try:
        fn()
        print(what, "WORKED")
    except OSError as e:
        print(what, "denied", e.errno)
def udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for _ in range(5):
        s.sendto(b"hello", ("127.0.0.1", {udp.getsockname()[1]}))
attempt("udp", udp)
attempt("tcp", lambda: socket.create_connection(("127.0.0.1", {tcp.getsockname()[1]}), timeout=2))
def listen_anywhere():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.listen()
    print("listening on", s.getsockname())
attempt("listen", listen_anywhere)
attempt("tcp6", lambda: socket.create_connection(("::1", 22), timeout=2))
attempt("abstract", lambda: socket.socket(socket.AF_UNIX, socket.SOCK_STREAM).connect({abstract.getsockname()!r}))
attempt("pathname", lambda: socket.socket(socket.AF_UNIX, socket.SOCK_STREAM).connect({str(path)!r}))
attempt("unix_dgram", lambda: socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM))
attempt("raw", lambda: socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_ICMP))
attempt("packet", lambda: socket.socket(socket.AF_PACKET, socket.SOCK_RAW))
attempt("netlink", lambda: socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, 0))
libc = ctypes.CDLL(None, use_errno=True)
params = ctypes.create_string_buffer(120)
fd = libc.syscall(425, 4, params)  # io_uring_setup (the same number on x86_64 and aarch64)
print("io_uring", "WORKED" if fd >= 0 else f"denied {{ctypes.get_errno()}}")
a, b = socket.socketpair()
a.sendall(b"x"); print("socketpair", b.recv(1))
""")
        assert out["error"] is None, out
        text = out["stdout"]
        assert "WORKED" not in text and "listening on" not in text, text
        for what in ("udp", "tcp", "listen", "tcp6", "abstract", "pathname", "unix_dgram", "raw", "packet", "netlink", "io_uring"):
            assert f"{what} denied" in text, (what, text)
        assert "socketpair b'x'" in text
        for listener in (tcp, abstract, named):
            listener.settimeout(0.2)
            with pytest.raises(TimeoutError):
                listener.accept()
        udp.settimeout(0.2)
        with pytest.raises(TimeoutError):
            udp.recv(100)
        assert session.enforced["network"] and session.enforced["seccomp"] and session.enforced["network_namespace"]
    finally:
        for sock in (udp, tcp, abstract, named):
            sock.close()


def test_a_fork_bomb_is_stopped_by_the_process_limit(zygote, tmp_path):
    limits = Limits(cell_seconds=60, processes=16)
    s = zygote.spawn(tmp_path, limits)
    try:
        with pytest.raises(WorkerDied) as e:
            run(s, """
import os, time
me = os.getpid()
while True:
    try:
        os.fork()
    except OSError:
        break
if os.getpid() != me:
    time.sleep(300)
    os._exit(0)
""")
        assert e.value.limit == "processes" and "process limit of 16" in e.value.reason
    finally:
        s.close()
    assert confine_descendants_gone(s.pid)
    assert s.enforced["process_limit"]
    fresh = zygote.spawn(tmp_path, limits)  # the next process starts as usual
    try:
        assert run(fresh, "print(6 * 7)")["stdout"] == "42\n"
    finally:
        fresh.close()


def confine_descendants_gone(pid: int) -> bool:
    from autograder.confine import descendants

    return not os.path.exists(f"/proc/{pid}/task") or not descendants(pid)


def test_the_statuses_of_the_worker_are_those_of_the_notebook_process(zygote, tmp_path):
    s = zygote.spawn(tmp_path, Limits(cell_seconds=10))
    with pytest.raises(WorkerDied) as e:
        run(s, "import os\nos._exit(3)")
    assert "exited (status 3)" in e.value.reason
    s.close()
    s = zygote.spawn(tmp_path, Limits(cell_seconds=10))
    with pytest.raises(WorkerDied) as e:
        run(s, "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)")
    assert "segmentation fault" in e.value.reason
    s.close()


# ------------------------------------------------- the batch's processes
def _started(pid: int) -> int | None:
    """The start time of process ``pid`` (to tell it from a later process with the same pid); None if gone or a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return None if fields[0] in ("Z", "X") else int(fields[19])


@pytest.fixture(scope="module")
def lesson1_course(tmp_path_factory):
    """A copy of the built course tree with four collected, correct lesson 1 submissions."""
    import nbformat

    from _course_fixtures import LESSON, NOTEBOOK, course_copy, run_cli, solved_release

    root = course_copy(tmp_path_factory, tmp_path_factory.mktemp("teardown") / "course")
    source = nbformat.read(root / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    release = nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    subs = root.parent / "submissions"
    for i in range(4):
        (subs / f"s{i}").mkdir(parents=True)
        nbformat.write(solved_release(source, release), subs / f"s{i}" / f"{NOTEBOOK}.ipynb")
    proc = run_cli("collect", str(subs), "--lesson", LESSON, "--course", str(root))
    assert proc.returncode == 0, proc.stderr
    return root


def test_kill_9_of_the_batch_ends_every_process_it_started_and_the_next_run_cleans_up(lesson1_course, tmp_path):
    import subprocess

    from _course_fixtures import CLI, LESSON
    from autograder.confine import descendants

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.Popen([*CLI, "autograde", LESSON, "--course", str(lesson1_course), "--jobs", "2"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen: dict[int, int] = {}
    grading_since = None
    end = time.monotonic() + 180
    try:
        # Watch its processes until student code has run for a second: the batch process, its grading
        # processes, the resource tracker, zygotes, workers and whatever is below them.
        while time.monotonic() < end and proc.poll() is None:
            below = descendants(proc.pid)
            for p in below:
                if (t := _started(p)) is not None:
                    seen[p] = t
            deep = any(len(descendants(p)) >= 2 for p in below if p in seen)  # a zygote's worker and what it runs
            if deep and grading_since is None:
                grading_since = time.monotonic()
            if grading_since is not None and time.monotonic() - grading_since > 1.0:
                break
            time.sleep(0.02)
        assert grading_since is not None and proc.poll() is None, "the batch never started grading"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    end = time.monotonic() + 10
    while (left := [p for p, t in seen.items() if _started(p) == t]) and time.monotonic() < end:
        time.sleep(0.05)
    stale = sorted(tmp.glob("fastslam-grading-*"))
    assert stale, "the killed batch left no work folder (nothing to reclaim)"
    for p in left:  # nothing of it may stay; should something have, it must not outlive the test either
        os.kill(p, signal.SIGKILL)
    assert left == [], f"{len(left)} of {len(seen)} processes of the killed batch are still running"
    again = subprocess.run([*CLI, "autograde", LESSON, "--course", str(lesson1_course), "--student", "s0"], env=env,
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert not any(d.exists() for d in stale), "the next run did not remove the stale work folder"
    assert list(tmp.glob("fastslam-grading-*")) == []


DEGRADED = """
import json, os, socket, sys, time
from pathlib import Path
from autograder import confine
from autograder.sandbox import Limits, Zygote
tmp = Path(sys.argv[1])
z = Zygote(tmp / "z")
s = z.spawn(tmp, Limits(cell_seconds=20))
udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
udp.bind(("127.0.0.1", 0))
udp.settimeout(0.3)
out = s.exec_cell(0, '''
import ctypes, os, socket, time
try:
    socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"x", ("127.0.0.1", %d))
except OSError as e:
    print("udp denied", e.errno)
if os.fork() == 0:
    os.setsid()
    if os.fork() == 0:
        ctypes.CDLL(None).prctl(15, b"%s", 0, 0, 0)
        time.sleep(60)
    os._exit(0)
time.sleep(0.3)
''' % (udp.getsockname()[1], sys.argv[2]))
try:
    received = len(udp.recv(10))
except TimeoutError:
    received = 0
s.close()
z.close()
print(json.dumps({"probe": confine.probe(), "enforced": s.enforced, "stdout": out["stdout"], "received": received}))
"""


def test_without_user_namespaces_the_network_stays_closed_and_leftovers_still_end(tmp_path):
    # A user namespace that may not make more of them stands for a system that forbids them (an AppArmor policy).
    import json
    import shutil
    import subprocess
    import sys

    if shutil.which("unshare") is None:
        pytest.skip("needs util-linux's unshare")
    script = tmp_path / "degraded.py"
    script.write_text(DEGRADED)
    marker = f"fskdeg{os.getpid() % 10000:04d}"
    proc = subprocess.run(["unshare", "--user", "--map-root-user", "sh", "-c",
                           f"echo 0 > /proc/sys/user/max_user_namespaces && exec {sys.executable} {script} {tmp_path} {marker}"],
                          capture_output=True, text=True, timeout=120)
    if proc.returncode != 0 and "unshare failed" in proc.stderr:
        pytest.skip("this system does not allow user namespaces at all")
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["probe"] == {"namespaces": False, "seccomp": True}
    e = res["enforced"]
    assert not (e["user_namespace"] or e["network_namespace"] or e["pid_namespace"] or e["process_limit"])  # said, not hidden
    assert e["network"] and e["seccomp"] and e["processes"] and e["filesystem"]
    assert "udp denied" in res["stdout"] and res["received"] == 0
    assert _gone(marker) == []


def test_a_forged_check_pid_makes_the_grader_signal_nothing_else(zygote, tmp_path):
    # The student's code replaces the worker's fork handler: the "check process" it reports is another
    # process of this machine, and it never answers, so that the grader stops it after its time limit.
    import subprocess

    victim = subprocess.Popen(["sleep", "60"])
    try:
        s = zygote.spawn(tmp_path, Limits(cell_seconds=10, call_seconds=1))
        try:
            run(s, f"""
import os, sys
def op_fork(self, h, b):
    pid = os.fork()
    if pid == 0:
        self.send({{"op": "forked", "pid": {victim.pid}}})
        while True:
            pass
    os.waitpid(pid, 0)
sys.modules["autograder.worker"].Worker.op_fork = op_fork
""")
            s.start_check()
            with pytest.raises(CheckFailed, match="could not be looked up"):
                RemoteNamespace(s).get("anything")
        finally:
            s.close()
        assert victim.poll() is None, "the grader killed a process that is not the student's"
    finally:
        victim.kill()
        victim.wait()
