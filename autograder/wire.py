"""The message format between the grader and the process running student code.

Both sides import this module; it needs only the standard library and NumPy,
and it never unpickles: a message is a small JSON header plus raw array
buffers, and decoding builds nothing but plain data (numbers, strings,
tuples, lists, dicts, numeric NumPy arrays, random generators, records). What
the student's process sends is untrusted, so decoding checks sizes, nesting,
dtypes and shapes, and fails with :class:`WireError`.

A frame on the socket::

    b"FSK1" | header length (u32) | buffer count (u32) | buffer lengths (u64 each) | header | buffers

Values are encoded as JSON: ``None``, booleans, ints, floats and strings as
themselves, everything else as a tagged object ``{"$": tag, ...}``: ``tuple``,
``list``, ``dict``, ``nd`` (array), ``np`` (NumPy scalar), ``rng`` (a
``numpy.random.Generator`` by its bit generator state), ``rec`` (a dataclass
instance or :class:`Record`), ``cb`` and ``h`` (references to callables and
objects that stay on the other side, see :class:`Refs`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import struct
from typing import Any, Callable

import numpy as np

__all__ = ["WireError", "Record", "Recorder", "Refs", "Channel", "encode", "decode", "mutables", "write_back", "MAX_MESSAGE",
           "MAX_HEADER"]

MAGIC = b"FSK1"
#: Largest message accepted from the other side [bytes] (the grader lowers it to the student's memory limit).
MAX_MESSAGE = 512 * 2**20
#: Largest JSON header accepted from the student's process [bytes]: checked before a byte of it is read.
MAX_HEADER = 2**20
#: Most buffers one message may carry.
MAX_BUFFERS = 10_000
MAX_DEPTH = 40
#: Most values one decoded message may hold.
MAX_ITEMS = 500_000
_DTYPE_KINDS = "biufc"
#: The bit generators a random generator may have, by the name NumPy gives their state.
_BIT_GENERATORS = {"PCG64": np.random.PCG64, "PCG64DXSM": np.random.PCG64DXSM, "MT19937": np.random.MT19937,
                   "Philox": np.random.Philox, "SFC64": np.random.SFC64}


class WireError(ValueError):
    """A message is malformed, too large, or holds a value that cannot be sent."""


class Record:
    """Read-only attributes standing in for a dataclass instance of a class the receiver does not have."""

    __slots__ = ("_name", "_fields")

    def __init__(self, name: str, fields: dict[str, Any]):
        object.__setattr__(self, "_name", str(name))
        object.__setattr__(self, "_fields", dict(fields))

    def __getattr__(self, key: str) -> Any:
        # Names with an underscore are never fields: protocol lookups (``__array_interface__``,
        # ``__array__``, ``__index__``, ...) made by NumPy or Python on a record must not reach data
        # that the other side chose.
        if key.startswith("_"):
            raise AttributeError(f"{self._name} has no attribute {key!r}")
        try:
            return self._fields[key]
        except KeyError:
            raise AttributeError(f"{self._name} has no attribute {key!r}") from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"{self._name} is read-only")

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self._fields.items())
        return f"{self._name}({inner})"


class Recorder:
    """A callback that records its first argument (a step number), run wherever it is called.

    Sent to the student's process it becomes a local function there (no round
    trip per call); the numbers come back with the call's result.
    """

    def __init__(self) -> None:
        self.calls: list[Any] = []

    def __call__(self, k: Any, *args: Any, **kwargs: Any) -> None:
        self.calls.append(k)


class Refs:
    """The objects of one side that the other side refers to by number.

    ``local`` resolves a number sent back by the other side to the object it
    stands for; ``remote`` turns a number the other side sent into a proxy
    (set by the owner of the connection).
    """

    def __init__(self, remote: Callable[[str, int, dict], Any] | None = None):
        self._objects: dict[int, Any] = {}
        self._ids: dict[int, int] = {}
        self.remote = remote

    def add(self, obj: Any) -> int:
        key = id(obj)
        if key in self._ids:
            return self._ids[key]
        n = len(self._objects) + 1
        self._objects[n] = obj
        self._ids[key] = n
        return n

    def get(self, n: Any) -> Any:
        try:
            return self._objects[int(n)]
        except (KeyError, TypeError, ValueError):
            raise WireError(f"unknown reference {n!r}") from None


# ----------------------------------------------------------------- encoding
def encode(value: Any, buffers: list[bytes], refs: Refs, *, fallback: Callable[[Any], Any] | None = None,
           prepare: Callable[[Any], Any] | None = None) -> Any:
    """``value`` as JSON-able data; array contents are appended to ``buffers``.

    ``fallback(obj)`` encodes what has no data form (it returns a reference
    tag); without it such a value raises :class:`WireError`. ``prepare(obj)``
    may replace a dataclass instance before it is sent (to leave out fields).
    """

    def enc(value: Any, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise WireError("value nested too deeply to send")
        t = type(value)
        if t is np.ndarray:
            if value.dtype.kind not in _DTYPE_KINDS or value.dtype.fields is not None:
                return _other(value, fallback)
            a = np.ascontiguousarray(value).reshape(value.shape)  # ascontiguousarray makes a 0-d array 1-d
            if not a.dtype.isnative:
                a = a.astype(a.dtype.newbyteorder("="))
            buffers.append(a.tobytes())
            return {"$": "nd", "dtype": a.dtype.str, "shape": list(a.shape), "buf": len(buffers) - 1}
        if value is None or t is bool or t is str:
            return value
        if t is float:
            return _float(value)
        if t is int:
            return value
        if t is tuple:
            return {"$": "tuple", "items": [enc(v, depth + 1) for v in value]}
        if t is list:
            return {"$": "list", "items": [enc(v, depth + 1) for v in value]}
        if t is dict:
            return {"$": "dict", "items": [[enc(k, depth + 1), enc(v, depth + 1)] for k, v in value.items()]}
        if isinstance(value, np.generic):
            if value.dtype.kind not in _DTYPE_KINDS:
                return _other(value, fallback)
            return {"$": "np", "dtype": value.dtype.str, "v": enc(value.item(), depth + 1)}
        if isinstance(value, (bool, str)):
            return bool(value) if isinstance(value, bool) else str(value)
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float):
            return _float(float(value))
        if isinstance(value, complex):
            return {"$": "complex", "re": _float(value.real), "im": _float(value.imag)}
        if isinstance(value, np.ndarray):
            return enc(np.asarray(value), depth)
        if isinstance(value, np.random.Generator):
            bg = value.bit_generator
            if type(bg) is np.random.PCG64:
                st = bg.state
                return {"$": "rng", "pcg64": [st["state"]["state"], st["state"]["inc"], st["has_uint32"], st["uinteger"]]}
            if type(bg).__name__ not in _BIT_GENERATORS:
                return _other(value, fallback)
            return {"$": "rng", "state": enc(bg.state, depth + 1)}
        if isinstance(value, tuple) and not hasattr(value, "_fields"):
            return {"$": "tuple", "items": [enc(v, depth + 1) for v in value]}
        if isinstance(value, list):
            return {"$": "list", "items": [enc(v, depth + 1) for v in value]}
        if isinstance(value, dict):
            return {"$": "dict", "items": [[enc(k, depth + 1), enc(v, depth + 1)] for k, v in value.items()]}
        if isinstance(value, Record):
            return {"$": "rec", "cls": value._name, "fields": enc(value._fields, depth + 1)}
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            if prepare is not None:
                value = prepare(value)
            cls = type(value)
            fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
            return {"$": "rec", "cls": f"{cls.__module__}.{cls.__qualname__}", "fields": enc(fields, depth + 1)}
        return _other(value, fallback)

    return enc(value, 0)


def _float(x: float) -> Any:
    return x if math.isfinite(x) else {"$": "float", "v": repr(x)}


def _other(value: Any, fallback: Callable[[Any], Any] | None) -> Any:
    if fallback is None:
        raise WireError(f"cannot send a value of type {type(value).__name__}")
    return fallback(value)


# ----------------------------------------------------------------- decoding
def decode(data: Any, buffers: list[bytes], refs: Refs, *, records: Callable[[str, dict], Any] | None = None) -> Any:
    """The value ``data`` (from :func:`encode`) stands for, checked as untrusted input.

    ``records(name, fields)`` builds a record (default: :class:`Record`).
    """
    count = [0]
    used: set[int] = set()  # buffers an array was made of already

    def dec(d: Any, depth: int) -> Any:
        count[0] += 1
        if count[0] > MAX_ITEMS:
            raise WireError("message holds too many values")
        if depth > MAX_DEPTH:
            raise WireError("message nested too deeply")
        if d is None or isinstance(d, (bool, int, float, str)):
            return d
        if not isinstance(d, dict) or not isinstance(d.get("$"), str):
            raise WireError("malformed value in message")
        tag = d["$"]
        if tag in ("tuple", "list"):
            items = d.get("items")
            if not isinstance(items, list):
                raise WireError(f"malformed {tag} in message")
            out = [dec(v, depth + 1) for v in items]
            return tuple(out) if tag == "tuple" else out
        if tag == "dict":
            items = d.get("items")
            if not isinstance(items, list) or not all(isinstance(p, list) and len(p) == 2 for p in items):
                raise WireError("malformed dict in message")
            out = {}
            for k, v in items:
                key = dec(k, depth + 1)
                if not isinstance(key, (str, int, float, bool, type(None), tuple)):
                    raise WireError("unhashable dict key in message")
                out[key] = dec(v, depth + 1)
            return out
        if tag == "nd":
            return _array(d, buffers, used)
        if tag == "np":
            dt = _dtype(d.get("dtype"))
            v = d.get("v")
            if isinstance(v, dict) and v.get("$") in ("float", "complex"):
                v = dec(v, depth + 1)
            if not isinstance(v, (bool, int, float, complex)):
                raise WireError("malformed NumPy scalar in message")
            try:
                return dt.type(v)
            except (OverflowError, ValueError, TypeError):
                raise WireError(f"NumPy scalar {str(v)[:40]} does not fit {dt}") from None
        if tag == "float":
            v = d.get("v")
            if v not in ("nan", "inf", "-inf"):
                raise WireError("malformed float in message")
            return float(v)
        if tag == "complex":
            re, im = dec(d.get("re"), depth + 1), dec(d.get("im"), depth + 1)
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (re, im)):
                raise WireError("malformed complex number in message")
            try:
                return complex(re, im)
            except OverflowError:
                raise WireError("complex number out of range in message") from None
        if tag == "rng":
            if "pcg64" in d:
                st = d["pcg64"]
                if not (isinstance(st, list) and len(st) == 4 and all(isinstance(v, int) for v in st)):
                    raise WireError("malformed random generator in message")
                return _generator({"bit_generator": "PCG64", "state": {"state": st[0], "inc": st[1]},
                                   "has_uint32": st[2], "uinteger": st[3]})
            return _generator(dec(d.get("state"), depth + 1))
        if tag == "rec":
            name, fields = d.get("cls"), dec(d.get("fields"), depth + 1)
            if not isinstance(name, str) or not isinstance(fields, dict) or not all(isinstance(k, str) for k in fields):
                raise WireError("malformed record in message")
            return (records or Record)(name, fields)
        if tag in ("cb", "h", "recorder"):
            if refs.remote is None or not isinstance(d.get("id"), int):
                raise WireError("unexpected reference in message")
            return refs.remote(tag, d["id"], d)
        if tag == "ref":  # one of the receiver's own objects, sent back
            return refs.get(d.get("id"))
        raise WireError(f"unknown value tag {tag!r} in message")

    try:
        return dec(data, 0)
    except RecursionError:
        raise WireError("message nested too deeply") from None


def _dtype(s: Any) -> np.dtype:
    try:
        dt = np.dtype(s) if isinstance(s, str) and len(s) < 16 else None
    except TypeError:
        dt = None
    if dt is None or dt.kind not in _DTYPE_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise WireError(f"array of unsupported dtype {s!r} in message")
    return dt


def _array(d: dict, buffers: list[bytes], used: set[int]) -> np.ndarray:
    dt = _dtype(d.get("dtype"))
    shape, i = d.get("shape"), d.get("buf")
    if not (isinstance(shape, list) and len(shape) <= 32 and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise WireError("array of malformed shape in message")
    if not isinstance(i, int) or not 0 <= i < len(buffers):
        raise WireError("array without its data in message")
    buf = buffers[i]
    if math.prod(shape) * dt.itemsize != len(buf):
        raise WireError(f"array data of {len(buf)} bytes does not fit shape {tuple(shape)} and dtype {dt}")
    if isinstance(buf, bytearray) and i not in used:
        # The channel read the data into a buffer of its own: the first array made of it uses it as it is (no copy).
        used.add(i)
        return np.frombuffer(buf, dtype=dt).reshape(shape)
    return np.frombuffer(buf, dtype=dt).reshape(shape).copy()


def _generator(state: Any) -> np.random.Generator:
    kind = _BIT_GENERATORS.get(state.get("bit_generator")) if isinstance(state, dict) else None
    if kind is None:
        raise WireError("malformed random generator in message")
    bg = kind(0)
    try:
        bg.state = state
    except (TypeError, ValueError, KeyError, OverflowError) as e:
        raise WireError(f"malformed random generator state in message: {e}") from None
    return np.random.Generator(bg)


# ------------------------------------------------- arguments changed in place
def mutables(args: tuple, kwargs: dict):
    """``(key, value)`` of the top-level array and generator arguments of a call (keys ``"0"``, ``"k:name"``)."""
    for i, v in enumerate(args):
        if isinstance(v, (np.ndarray, np.random.Generator)):
            yield str(i), v
    for k, v in kwargs.items():
        if isinstance(v, (np.ndarray, np.random.Generator)):
            yield f"k:{k}", v


def write_back(args: tuple, kwargs: dict, after: Any) -> None:
    """Give the caller's arrays and generators the contents the callee left them with (it may change them in place)."""
    if not isinstance(after, dict):
        return
    for key, new in after.items():
        if not isinstance(key, str):
            continue
        if key.startswith("k:"):
            orig = kwargs.get(key[2:])
        elif key.isdigit() and int(key) < len(args):
            orig = args[int(key)]
        else:
            continue
        if isinstance(orig, np.random.Generator) and isinstance(new, np.random.Generator):
            if type(orig.bit_generator) is type(new.bit_generator):
                orig.bit_generator.state = new.bit_generator.state
        elif isinstance(orig, np.ndarray) and isinstance(new, np.ndarray) and orig.flags.writeable:
            if orig.shape == new.shape and np.can_cast(new.dtype, orig.dtype, casting="same_kind"):
                np.copyto(orig, new, casting="same_kind")


# -------------------------------------------------------------- the socket
class Channel:
    """Framed messages over a stream socket, with a receive buffer (few system calls per message).

    ``limit`` bounds the array data of one received message and ``max_header``
    its JSON header [bytes]; both are checked from the frame's first bytes,
    before anything else of the message is read, so a message over a limit
    costs the receiver no memory. Buffers are read straight into buffers of
    their own (one copy of the data, which :func:`decode` turns into arrays
    without another).
    """

    def __init__(self, sock: socket.socket, limit: int = MAX_MESSAGE, max_header: int = MAX_HEADER):
        self.sock, self.limit, self.max_header = sock, int(limit), int(max_header)
        self._buf = bytearray()
        self._timeout: float | None = sock.gettimeout()

    def send(self, header: dict, buffers: list[bytes] = (), *, max_header: int | None = None) -> None:
        """Send one message (``header`` must be JSON-able).

        With ``max_header``, a header longer than that raises :class:`WireError`
        and nothing is sent (the receiver would refuse it).
        """
        h = json.dumps(header, separators=(",", ":")).encode()
        if max_header is not None and len(h) > max_header:
            raise WireError(f"it needs a message header of {len(h) / 2**20:.1f} MiB, more than the limit of "
                            f"{max_header / 2**20:g} MiB (return NumPy arrays rather than long lists)")
        head = MAGIC + struct.pack(f"<II{len(buffers)}Q", len(h), len(buffers), *(len(b) for b in buffers)) + h
        small = sum(len(b) for b in buffers) < 65536
        if small:
            self.sock.sendall(b"".join([head, *buffers]))
            return
        self.sock.sendall(head)
        for b in buffers:
            self.sock.sendall(b)

    def recv(self, timeout: float | None = None) -> tuple[dict, list[bytearray]]:
        """Receive one message: :class:`EOFError` when the other side has gone, :class:`TimeoutError` after ``timeout`` [s].

        A :class:`WireError` leaves the stream out of step: the caller must stop using the channel.
        """
        import time

        deadline = None if timeout is None else time.monotonic() + timeout
        got: list[bytearray] = []  # what this message has consumed so far, given back on a timeout
        try:
            return self._recv(deadline, got)
        except TimeoutError:
            self._buf[:0] = b"".join(got)  # the stream stays in step: the next call reads the message from its start
            raise

    def _recv(self, deadline: float | None, got: list[bytearray]) -> tuple[dict, list[bytearray]]:
        def read(n: int) -> bytearray:
            got.append(self._read(n, deadline))
            return got[-1]

        prefix = read(12)
        if prefix[:4] != MAGIC:
            raise WireError("message does not start with the protocol's magic bytes")
        n_header, n_buffers = struct.unpack_from("<II", prefix, 4)
        if n_header > self.max_header:
            raise WireError(f"message header of {n_header} bytes exceeds the limit of {self.max_header} bytes")
        if n_buffers > MAX_BUFFERS:
            raise WireError(f"message with {n_buffers} buffers, more than the limit of {MAX_BUFFERS}")
        lens = struct.unpack(f"<{n_buffers}Q", read(8 * n_buffers))
        if sum(lens) > self.limit:
            raise WireError(f"message data of {sum(lens)} bytes exceeds the limit of {self.limit} bytes")
        raw = read(n_header)
        try:
            header = json.loads(bytes(raw))
        except (ValueError, RecursionError) as e:
            raise WireError(f"message header is not valid JSON: {str(e)[:200]}") from None
        if not isinstance(header, dict):
            raise WireError("message header is not a JSON object")
        return header, [read(n) for n in lens]

    def _read(self, n: int, deadline: float | None) -> bytearray:
        """Exactly ``n`` bytes of the stream, in a buffer of their own."""
        out = bytearray(n)
        view = memoryview(out)
        have = min(n, len(self._buf))
        view[:have] = self._buf[:have]
        del self._buf[:have]
        while have < n:
            try:
                self._wait(deadline)
                if n - have >= 65536:
                    got = self.sock.recv_into(view[have:])  # large data: straight into place
                else:
                    chunk = self.sock.recv(1 << 16)  # small messages: read ahead, few system calls
                    got = min(len(chunk), n - have)
                    view[have:have + got] = chunk[:got]
                    self._buf += chunk[got:]
            except TimeoutError:  # (socket.timeout is TimeoutError)
                self._buf[:0] = view[:have]  # given back: see recv
                raise
            if not got:
                raise EOFError("connection closed")
            have += got
        return out

    def _wait(self, deadline: float | None) -> None:
        """Set the socket's timeout for the next read (raises :class:`TimeoutError` past ``deadline``)."""
        import time

        timeout = None
        if deadline is not None:
            timeout = deadline - time.monotonic()
            if timeout <= 0:
                raise TimeoutError
        if (timeout is None) != (self._timeout is None) or (timeout is not None and abs(timeout - self._timeout) > 0.5):
            # Changing it is a system call: only when it matters (half a second of slack).
            self.sock.settimeout(timeout)
            self._timeout = timeout
