"""The wire between the grader and student code, as untrusted input: limits before allocation, plain data only.

What the student's process sends is checked before the grader allocates for
it (header and data sizes come first), decodes to plain data built here
(no class, module or function is looked up by a name the student sent),
never overwrites the grader's arguments, and a reply that cannot be sent is
reported with its reason. The grading process's own peak memory under a
hostile reply is measured in a subprocess.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from autograder import wire
from autograder.sandbox import Limits, RemoteNamespace, StudentError, Zygote, _exception, _records, confinement_available
from sim.course.checks import CheckFailed, call

needs_sandbox = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")


def _frame(header: bytes, buffers: list[bytes] = (), claimed: list[int] | None = None) -> bytes:
    lens = claimed if claimed is not None else [len(b) for b in buffers]
    return wire.MAGIC + struct.pack(f"<II{len(lens)}Q", len(header), len(lens), *lens) + header + b"".join(buffers)


@pytest.fixture
def pair():
    a, b = socket.socketpair()
    yield wire.Channel(a, limit=2**20, max_header=4096), b
    a.close()
    b.close()


# ------------------------------------------------------------ the channel
def test_a_header_over_the_limit_is_refused_from_the_frame_prefix_alone(pair):
    chan, peer = pair
    peer.sendall(wire.MAGIC + struct.pack("<II", 40 * 2**20, 0))  # claims 40 MiB of header, sends none of it
    with pytest.raises(wire.WireError, match="header of 41943040 bytes exceeds the limit of 4096"):
        chan.recv(timeout=5)


def test_data_over_the_limit_is_refused_before_it_is_read(pair):
    chan, peer = pair
    peer.sendall(_frame(b"{}", claimed=[2**30]))
    with pytest.raises(wire.WireError, match="data of 1073741824 bytes exceeds the limit of 1048576"):
        chan.recv(timeout=5)


def test_too_many_buffers_are_refused(pair):
    chan, peer = pair
    peer.sendall(wire.MAGIC + struct.pack("<II", 2, wire.MAX_BUFFERS + 1))
    with pytest.raises(wire.WireError, match="buffers"):
        chan.recv(timeout=5)


def test_a_timeout_in_the_middle_of_a_message_keeps_the_stream_in_step(pair):
    chan, peer = pair
    data = np.arange(50_000, dtype=np.float64)  # large enough to be read straight into place
    buffers: list[bytes] = []
    msg = _frame(json.dumps({"op": "x", "v": wire.encode(data, buffers, wire.Refs())}).encode(), buffers)
    for cut in (5, 14, 40, len(msg) - 100):
        sender = threading.Thread(target=peer.sendall, args=(msg[:cut],))
        sender.start()  # (a socket pair holds less than the message: the sender needs a reader)
        with pytest.raises(TimeoutError):
            while True:
                chan.recv(timeout=0.2)
        sender.join()
        sender = threading.Thread(target=peer.sendall, args=(msg[cut:],))
        sender.start()
        header, got = chan.recv(timeout=5)
        sender.join()
        assert header["op"] == "x"
        np.testing.assert_array_equal(wire.decode(header["v"], got, wire.Refs()), data)


def test_received_arrays_use_the_channels_buffer_once_and_copies_after():
    a = np.arange(6.0)
    buffers: list[bytes] = []
    enc = wire.encode((a, a), buffers, wire.Refs())
    enc["items"][1]["buf"] = enc["items"][0]["buf"]  # two arrays of one buffer
    x, y = wire.decode(enc, [bytearray(buffers[0])], wire.Refs())
    x[0] = 99.0
    assert y[0] == 0.0  # not aliased


@pytest.mark.parametrize("shape", [(), (0,), (1,), (3, 1), (2, 0, 4)])
def test_arrays_arrive_with_their_shape_and_values(shape):
    a = np.arange(float(np.prod(shape, dtype=int))).reshape(shape) + 0.5
    buffers: list[bytes] = []
    out = wire.decode(wire.encode(a, buffers, wire.Refs()), [bytearray(b) for b in buffers], wire.Refs())
    assert out.shape == a.shape and out.dtype == a.dtype and np.array_equal(out, a)


def test_send_refuses_a_header_the_receiver_would_refuse(pair):
    chan, _ = pair
    with pytest.raises(wire.WireError, match="message header of"):
        chan.send({"v": list(range(10_000))}, max_header=4096)


# ------------------------------------------------------------- decoding
@pytest.mark.parametrize("value", [
    {"$": "np", "dtype": "<f8", "v": [1.0, 2.0]},           # a list where a scalar belongs
    {"$": "np", "dtype": "<i1", "v": 1000},                  # does not fit
    {"$": "np", "dtype": "<f8", "v": "1e5"},
    {"$": "complex", "re": "1", "im": 2},
    {"$": "complex", "re": [1], "im": 2},
    {"$": "rng", "state": {"$": "dict", "items": [["bit_generator", "RandomState"]]}},
    {"$": "rng", "state": {"$": "dict", "items": [["bit_generator", "__class__"]]}},
    {"$": "nd", "dtype": "|O", "shape": [1], "buf": 0},
    {"$": "nd", "dtype": "<f8", "shape": [3], "buf": 0},    # 8 bytes for 3 floats
    {"$": "dict", "items": [[{"$": "list", "items": []}, 1]]},  # unhashable key
    {"$": "unknown"},
])
def test_malformed_values_are_refused_with_a_wire_error(value):
    with pytest.raises(wire.WireError):
        wire.decode(value, [bytearray(8)], wire.Refs())


def test_records_answer_no_protocol_names():
    bad = {"data": (8, False), "shape": (4,), "typestr": "<i8", "version": 3}
    r = wire.Record("Indices", {"__array_interface__": bad, "__len__": 3, "_fields": 1, "idx": [1, 2]})
    assert r.idx == [1, 2]
    for name in ("__array_interface__", "__array__", "__len__", "_private"):
        with pytest.raises(AttributeError):
            getattr(r, name)
    a = np.asarray(r)  # an object scalar, never an array of the memory it names
    assert a.shape == () and a.dtype == object


def test_records_are_built_from_an_allow_list_without_importing_what_they_name():
    import sim.log  # noqa: F401  (the allow-list's own module; importing it is no lookup by the student's name)

    before = set(sys.modules)
    for name in ("sim.__main__.Trap", "os.system", "solutions.models.Hidden", "autograder.checks.lesson1.X"):
        rec = _records(name, {"value": 1})
        assert isinstance(rec, wire.Record) and rec.value == 1
    assert set(sys.modules) == before
    with pytest.raises(wire.WireError, match="Log that cannot be rebuilt"):
        _records("sim.log.Log", {"nonsense": 1})


def test_student_exceptions_are_rebuilt_only_as_plain_built_in_ones():
    assert type(_exception({"type": "ValueError", "message": "m"})) is ValueError
    for name in ("SystemExit", "KeyboardInterrupt", "GeneratorExit", "BaseException", "Exception", "__import__", "exit"):
        e = _exception({"type": name, "message": "m"})
        assert type(e) is StudentError and isinstance(e, Exception), name


# ------------------------------------------------------- through a worker
@pytest.fixture(scope="module")
def zygote(tmp_path_factory):
    if not confinement_available():
        pytest.skip("needs Linux with Landlock")
    z = Zygote(tmp_path_factory.mktemp("zygote"))
    yield z
    z.close()


@pytest.fixture
def session(zygote, tmp_path):
    sandbox = tmp_path / "sandbox"
    sandbox.mkdir()
    s = zygote.spawn(sandbox, Limits(cell_seconds=20, call_seconds=10, cpu_seconds=30, memory_mib=512))
    yield s
    s.close()


@needs_sandbox
def test_a_result_that_cannot_be_sent_says_why(session):
    session.exec_cell(0, textwrap.dedent("""
        class Broken(dict):
            def items(self):
                raise RuntimeError("boom")
        def broken():
            return Broken(a=1)
        def many():
            return [float(i) for i in range(200_000)]
        def fine():
            return 1
    """))
    session.start_check()
    ns = RemoteNamespace(session)
    with pytest.raises(CheckFailed, match="cannot be sent back to the grader: encoding it raised RuntimeError: boom") as e:
        call(ns["broken"])
    assert "exit()" not in str(e.value)
    with pytest.raises(CheckFailed, match="cannot be sent back to the grader: it needs a message header of"):
        call(ns["many"])
    assert call(ns["fine"]) == 1  # the process is still there
    session.end_check()


@needs_sandbox
def test_the_graders_arguments_are_never_overwritten(session):
    session.exec_cell(0, "def scribble(a, b):\n    a[:] = 7\n    b['x'][:] = 7\n    return a.sum()")
    session.start_check()
    ns = RemoteNamespace(session)
    a, b = np.zeros(4), {"x": np.zeros(3)}
    changed: list[str] = []
    assert ns["scribble"].__remote_call__((a, b), {}, changed=changed) == 28.0
    assert not a.any() and not b["x"].any() and changed == ["0"]
    session.end_check()


PEAK = """
import json, resource, sys
from pathlib import Path
import numpy as np
from autograder.sandbox import Limits, RemoteNamespace, WorkerDied, Zygote
from sim.course.checks import CheckFailed, call

root = Path(sys.argv[1])
z = Zygote(root / "zygote")
out = {}
ATTACKS = {
    "header": "s.sendall(MAGIC + struct.pack('<II', 40 * 2**20, 0)); s.sendall(b'[' + b'0,' * (20 * 2**20 - 1) + b'0]')",
    "data": "s.sendall(MAGIC + struct.pack('<IIQ', 2, 1, 2**31) + b'{}'); s.sendall(b'x' * 2**26)",
}
for name, attack in ATTACKS.items():
    sandbox = root / name
    sandbox.mkdir()
    s = z.spawn(sandbox, Limits(cell_seconds=30, memory_mib=256))
    s.exec_cell(0, "x = 1")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    code = ("import gc, socket, struct\\nMAGIC = b'FSK1'\\n"
            "s = [o for o in gc.get_objects() if isinstance(o, socket.socket) and o.fileno() >= 0][0]\\n" + attack)
    try:
        s.exec_cell(1, code)
        out[name] = {"reason": None}
    except WorkerDied as e:
        out[name] = {"reason": e.reason}
    out[name]["grew_mib"] = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    s.close()
# An honest large result: the grader holds it once, not three times.
sandbox = root / "honest"
sandbox.mkdir()
s = z.spawn(sandbox, Limits(cell_seconds=60, call_seconds=60, memory_mib=1024))
s.exec_cell(0, "import numpy as np\\ndef big():\\n    return np.ones(2**24)")  # 128 MiB
s.start_check()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
value = call(RemoteNamespace(s)["big"], seconds=60)
out["honest"] = {"grew_mib": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024,
                 "ok": bool(value.shape == (2**24,) and value[0] == 1.0)}
s.end_check()
s.close()
z.close()
print(json.dumps(out))
"""


@needs_sandbox
def test_the_grading_process_does_not_grow_on_a_hostile_reply(tmp_path):
    proc = subprocess.run([sys.executable, "-c", PEAK, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "header of 41943040 bytes exceeds the limit" in out["header"]["reason"]
    assert "exceeds the limit of 268435456 bytes" in out["data"]["reason"]  # the student's own memory limit
    assert out["header"]["grew_mib"] < 8 and out["data"]["grew_mib"] < 8, out
    assert out["honest"]["ok"] and out["honest"]["grew_mib"] < 1.4 * 128, out
