"""The grader's sandbox and wire format, without a course: confinement, limits, remote calls, untrusted messages."""

from __future__ import annotations

import os
import socket
import struct

import numpy as np
import pytest

from autograder import wire
from autograder.sandbox import KIT_ROOT, Limits, RemoteNamespace, WorkerDied, Zygote, confinement_available
from sim.checks import CheckFailed, NotImplementedYet, call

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
    pose, rng, twin = np.zeros(3), np.random.default_rng(4), np.random.default_rng(4)
    out, info = ns["move"](pose, rng)
    np.testing.assert_allclose(out, np.array([1.0, 0, 0]) + twin.normal(size=3))
    assert info == {"n": 3} and pose[0] == 1.0
    assert rng.random() == twin.random()  # the generator advanced as if the call had been local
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
    assert total == pytest.approx(twin.normal() + twin.normal())
    assert rng.random() == twin.random()  # draws made by our callback in the student's call advanced our generator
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
        assert s.enforced == {"filesystem": False, "network": False, "signals": False}
        out = run(s, "import os\nprint(os.getpid() != %d)\nx = bytearray(2**30)" % os.getpid())
        assert out["stdout"] == "True\n" and out["error"]["memory"]
        s.close()
    finally:
        z.close()
