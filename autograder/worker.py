"""The process that runs a student's code, and the zygote it is forked from.

This module runs in an interpreter started by the grader
(:mod:`autograder.sandbox`) with ``python -I -S``: no user site, no ``.pth``
files (so no editable-install finder), and ``sys.path`` limited to the Python
installation and the kit's ``sim`` package. It imports nothing of
``solutions`` or the hidden checks, and must never do so: whatever this
process holds, the student's code can read.

The **zygote** imports what notebooks need (NumPy, Matplotlib, the ``sim``
package), then forks one **worker** per request. Each worker, before any
student code runs, starts its own session, closes every inherited file, sets
its resource limits and moves to its own sandbox folder. Then
(:func:`autograder.confine.isolate`) it enters its own user, network and PID
namespaces and forks twice: it stays outside as the monitor, whose pid the
grader knows and whose exit status is that of the notebook's process; the
namespace's init reaps; and the process below the init runs the notebook. That
process gives up its capabilities, confines itself with Landlock
(:mod:`autograder.landlock`: it can read the Python installation and ``sim``,
write only its sandbox, and signal nothing outside) and installs the socket
filter (:func:`autograder.confine.filter_sockets`: no socket of any family).
When it ends, every process it started ends too. Then it serves the grader's
requests (:mod:`autograder.wire`):

``exec``     run one notebook cell, reply with its outputs
``fork``     fork a *check process* from the current state for one hidden check;
             requests go to it until it exits, then the worker says how it ended
``lookup``   describe a name of the notebook namespace (a reference to it)
``set/del``  change a name of the namespace (the check's reference functions)
``call``     call a referenced object with arguments; reply with the result, the
             new contents of array arguments it changed, and of generators
``getattr``  an attribute of a referenced object

Nothing sent back is trusted by the grader: it only carries values.
"""

from __future__ import annotations

import builtins
import io
import os
import resource
import signal
import socket
import sys
import traceback
from typing import Any

import numpy as np

from autograder import wire
from autograder.confine import die_with_parent

#: Returned by lookups of names the namespace does not have.
_MISSING = object()

#: What the worker reports as enforced (each True or False), in its "ready" message:
#: ``filesystem``, ``tcp``, ``signals``: Landlock (files; TCP connect/bind; signals and abstract UNIX sockets);
#: ``user_namespace``, ``network_namespace``, ``pid_namespace``: :func:`autograder.confine.isolate`;
#: ``processes``: every process the student's code starts ends with its process (by the PID namespace, or
#: else by a subreaper that kills them); ``process_limit``: the number of processes and threads is bounded;
#: ``seccomp``: socket() and io_uring refused; ``network``: no network and no other process's socket at all.
ENFORCED = ("filesystem", "tcp", "signals", "user_namespace", "network_namespace", "pid_namespace", "processes",
            "process_limit", "seccomp", "network")


# -------------------------------------------------------------- the zygote
def zygote(control_fd: int) -> None:
    """Serve spawn requests on ``control_fd`` until it closes."""
    die_with_parent()
    _preload()
    control = socket.socket(fileno=control_fd)
    children: dict[int, int | None] = {}
    while True:
        try:
            msg, fds, _, _ = socket.recv_fds(control, 1 << 20, 4)
        except OSError:
            return
        if not msg:
            return
        req = wire.json.loads(msg)
        op = req.get("op")
        if op == "spawn":
            me = os.getpid()
            pid = os.fork()
            if pid == 0:
                try:
                    control.close()
                    _worker(req, fds, me)
                finally:
                    os._exit(70)
            for fd in fds:
                os.close(fd)
            children[pid] = None
            control.sendall(wire.json.dumps({"pid": pid}).encode() + b"\n")
        elif op == "wait":
            pid = int(req["pid"])
            status = _wait(pid, float(req.get("timeout", 5.0)))
            children.pop(pid, None)
            control.sendall(wire.json.dumps({"pid": pid, "status": status}).encode() + b"\n")
        # reap finished workers nobody asked about
        for pid in list(children):
            try:
                done, st = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                children.pop(pid, None)
                continue
            if done:
                children.pop(pid, None)


def _wait(pid: int, timeout: float) -> dict:
    import time

    end = time.monotonic() + timeout
    while True:
        try:
            done, st = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return {"unknown": True}
        if done:
            return _status(st)
        if time.monotonic() > end:
            try:
                os.killpg(pid, signal.SIGKILL)
            except OSError:
                pass
            _, st = os.waitpid(pid, 0)
            return {**_status(st), "killed_by_zygote": True}
        time.sleep(0.01)


def _status(st: int) -> dict:
    if os.WIFSIGNALED(st):
        return {"signal": os.WTERMSIG(st)}
    return {"exit": os.WEXITSTATUS(st)}


def _preload() -> None:
    """Import what lessons use, once, so that every worker starts warm."""
    import importlib
    import pkgutil
    import warnings

    os.environ.setdefault("MPLBACKEND", "Agg")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
        from matplotlib import font_manager

        font_manager.findfont("DejaVu Sans")
        for mod in ("scipy.optimize", "scipy.linalg", "scipy.spatial", "scipy.stats", "IPython.display",
                    "IPython.core.inputtransformer2", "typing", "dataclasses", "numpy.typing"):
            try:
                importlib.import_module(mod)
            except Exception:
                pass
        import sim

        for info in pkgutil.walk_packages(sim.__path__, "sim."):
            if info.name in ("sim.world", "sim.record", "sim.cli", "sim.__main__"):
                continue  # PyBullet recording: not needed to grade, and slow to import
            try:
                importlib.import_module(info.name)
            except Exception:
                pass


# -------------------------------------------------------------- the worker
def _worker(req: dict, fds: list[int], zygote_pid: int) -> None:
    """Become one submission's process: limits, namespaces (:mod:`autograder.confine`), Landlock, the socket filter.

    This process (the pid the zygote returns) stays outside the new PID
    namespace as its monitor; the process that serves the grader, two forks
    below, returns from :func:`autograder.confine.isolate`.
    """
    sock_fd, out_fd = fds
    os.setsid()
    die_with_parent(zygote_pid)
    os.dup2(out_fd, 1)
    os.dup2(out_fd, 2)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.closerange(3, sock_fd)  # keep only stdin/stdout/stderr and the grader's socket
    os.closerange(sock_fd + 1, 1 << 16)
    sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", buffering=0), write_through=True)
    sys.stderr = sys.stdout
    sandbox = req["sandbox"]
    os.chdir(sandbox)
    os.environ.update({"HOME": sandbox, "TMPDIR": os.path.join(sandbox, "tmp")})
    os.makedirs(os.path.join(sandbox, "tmp"), exist_ok=True)
    _limits(req.get("limits", {}))
    sys.path[:] = [p for p in sys.path if p not in req.get("hide_paths", [])]
    for name in list(sys.modules):
        if name == "solutions" or name.startswith(("solutions.", "autograder.checks", "autograder.course")):
            del sys.modules[name]
    enforced = dict.fromkeys(ENFORCED, False)
    if req.get("confine", True):
        from autograder import confine, landlock

        enforced.update(confine.isolate(req.get("limits", {}).get("processes"), sock_fd))
        if enforced["user_namespace"]:
            confine.drop_capabilities()
        enforced.update(landlock.restrict(req["read"], [sandbox, os.devnull]))
        enforced["seccomp"] = enforced["network"] = confine.filter_sockets()
    sock = socket.socket(fileno=sock_fd)
    Worker(sock).serve({"op": "ready", "pid": os.getpid(), "enforced": enforced})


def _limits(limits: dict) -> None:
    def cap(which: int, value: Any) -> None:
        if value is None:
            return
        soft, hard = resource.getrlimit(which)
        value = int(value)
        if hard != resource.RLIM_INFINITY:
            value = min(value, hard)
        resource.setrlimit(which, (value, value if which != resource.RLIMIT_CPU else value + 5))

    if limits.get("memory_bytes"):
        cap(resource.RLIMIT_AS, _vm_size() + int(limits["memory_bytes"]))
    cap(resource.RLIMIT_CPU, limits.get("cpu_seconds"))
    cap(resource.RLIMIT_FSIZE, limits.get("file_bytes"))
    cap(resource.RLIMIT_NOFILE, limits.get("open_files"))
    cap(resource.RLIMIT_CORE, 0)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writing past the file size limit fails with an error instead


def _vm_size() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


class _Capture(io.TextIOBase):
    """A cell's stdout or stderr: keeps at most ``limit`` characters, counts the rest."""

    def __init__(self, limit: int):
        self.parts: list[str] = []
        self.size = 0
        self.dropped = 0
        self.limit = limit

    def writable(self) -> bool:
        return True

    def write(self, s: Any) -> int:
        s = str(s)
        room = self.limit - self.size
        if room > 0:
            self.parts.append(s[:room])
            self.size += min(len(s), room)
        self.dropped += max(0, len(s) - max(room, 0))
        return len(s)

    def text(self) -> str:
        return "".join(self.parts)


class _Shell:
    """What ``get_ipython()`` returns while grading: magics and shell commands are not run."""

    def __init__(self, note):
        self._note = note

    def run_line_magic(self, name: str, line: str = "", *a: Any, **k: Any) -> None:
        self._note(f"%{name} is not run while grading")

    def run_cell_magic(self, name: str, line: str = "", cell: str = "", *a: Any, **k: Any) -> None:
        self._note(f"%%{name} is not run while grading")

    def system(self, cmd: str, *a: Any, **k: Any) -> None:
        self._note("shell commands (!...) are not run while grading")

    getoutput = system

    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


class Worker:
    """Serves the grader's requests on one socket (see the module docstring)."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.chan = wire.Channel(sock, max_header=wire.MAX_MESSAGE)  # the grader's messages carry whole cells
        self.recorders: dict[int, wire.Recorder] = {}
        self.refs = wire.Refs(remote=self._stub)
        self.ns: dict[str, Any] = {"__name__": "__main__", "__builtins__": builtins}
        self.output_limit = 1 << 20
        try:
            from IPython.core.inputtransformer2 import TransformerManager

            self._transform = TransformerManager().transform_cell
        except Exception:  # IPython missing: cells must be plain Python
            self._transform = lambda s: s
        try:
            from IPython.display import display

            self.ns["display"] = display
        except Exception:
            pass

    # ------------------------------------------------------------ messages
    def send(self, header: dict, buffers: list[bytes] = ()) -> None:
        self.chan.send(header, list(buffers))

    def enc(self, value: Any, buffers: list[bytes]) -> Any:
        return wire.encode(value, buffers, self.refs, fallback=self._handle)

    def _handle(self, obj: Any) -> dict:
        if isinstance(obj, _Stub):
            return {"$": "ref", "id": obj.ref}
        return {"$": "h", "id": self.refs.add(obj), "type": type(obj).__name__, "callable": callable(obj)}

    def _record(self, name: str, fields: dict) -> Any:
        """A dataclass sent by the grader: the kit's own, or the notebook's class of that name, else a record."""
        import dataclasses
        import importlib

        module, _, qual = name.rpartition(".")
        cls = None
        if module.startswith("sim"):
            try:
                cls = getattr(importlib.import_module(module), qual)
            except Exception:
                cls = None
        if cls is None:
            cls = self.ns.get(qual)
        if isinstance(cls, type) and dataclasses.is_dataclass(cls):
            try:
                return cls(**fields)
            except Exception:
                pass
        return wire.Record(qual, fields)

    def dec(self, data: Any, buffers: list[bytes]) -> Any:
        return wire.decode(data, buffers, self.refs, records=self._record)

    def _stub(self, tag: str, n: int, d: dict) -> Any:
        if tag == "recorder":
            rec = wire.Recorder()
            self.recorders[n] = rec
            return rec
        if tag != "cb":
            raise wire.WireError("the grader sent a reference to one of its proxies")
        return _Stub(self, n, str(d.get("name", "function")))

    def serve(self, hello: dict | None = None) -> dict | None:
        """Handle requests until ``exit`` (returns None) or a reply to our own callback (returned)."""
        if hello is not None:
            self.send(hello)
        while True:
            try:
                header, buffers = self.chan.recv()
            except (EOFError, OSError):
                os._exit(0)
            op = header.get("op")
            if op in ("return", "raise"):
                return {"header": header, "buffers": buffers}
            if op == "exit":
                os._exit(0)
            try:
                getattr(self, f"op_{op}")(header, buffers)
            except wire.WireError as e:
                self.send({"op": "raise", "type": "WireError", "message": str(e), "where": ""})
            except Exception as e:  # noqa: BLE001: say what went wrong instead of ending the process without a reason
                self.send({"op": "raise", "type": "GraderError", "where": "",
                           "message": f"the grading process could not handle {str(op)[:20]!r}: {type(e).__name__}: {str(e)[:300]}"})

    # ------------------------------------------------------------- requests
    def op_ping(self, h: dict, b: list[bytes]) -> None:
        self.send({"op": "pong"})

    def op_exec(self, h: dict, b: list[bytes]) -> None:
        import warnings

        out, notes = _Capture(self.output_limit), []
        self.ns["get_ipython"] = lambda: _Shell(notes.append)
        error = None
        old = sys.stdout, sys.stderr
        sys.stdout = sys.stderr = out
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                code = compile(self._transform(str(h.get("source", ""))), f"<cell {int(h.get('cell', 0))}>", "exec")
                exec(code, self.ns)
        except BaseException as e:  # noqa: BLE001: a cell's SystemExit or KeyboardInterrupt is its error too
            error = _error(e)
        finally:
            sys.stdout, sys.stderr = old
            try:
                import matplotlib.pyplot as plt

                plt.close("all")
            except Exception:
                pass
        # The output travels as a buffer (the header stays small whatever was printed).
        self.send({"op": "cell_done", "dropped": out.dropped, "notes": [str(n)[:200] for n in notes[:20]], "error": error},
                  [out.text().encode("utf-8", errors="replace")])

    def op_fork(self, h: dict, b: list[bytes]) -> None:
        pid = os.fork()
        if pid == 0:
            self.serve({"op": "forked", "pid": os.getpid()})
            os._exit(0)
        _, st = os.waitpid(pid, 0)
        self.send({"op": "child_exit", "pid": pid, "status": _status(st)})

    def op_lookup(self, h: dict, b: list[bytes]) -> None:
        value = self.ns.get(str(h.get("name")), _MISSING)
        if value is _MISSING:
            self.send({"op": "return", "value": {"kind": "missing"}})
            return
        code = getattr(value, "__code__", None)
        filename = str(getattr(code, "co_filename", ""))
        notebook = filename.startswith("<cell ") and filename.endswith(">")
        info = {"kind": "object", "id": self.refs.add(value), "type": type(value).__name__, "callable": callable(value),
                "notebook": notebook, "name": str(getattr(value, "__name__", h.get("name"))),
                "cell": int(filename[6:-1]) if notebook and filename[6:-1].isdigit() else None}
        self.send({"op": "return", "value": info})

    def op_set(self, h: dict, b: list[bytes]) -> None:
        self.ns[str(h["name"])] = self.dec(h.get("value"), b)
        self.send({"op": "return", "value": None})

    def op_del(self, h: dict, b: list[bytes]) -> None:
        self.ns.pop(str(h["name"]), None)
        self.send({"op": "return", "value": None})

    def op_getattr(self, h: dict, b: list[bytes]) -> None:
        obj = self.refs.get(h.get("id"))
        try:
            value = getattr(obj, str(h.get("name")))
        except BaseException as e:  # noqa: BLE001
            self.send({"op": "raise", **_error(e)})
            return
        self._reply(value)

    def op_call(self, h: dict, b: list[bytes]) -> None:
        fn = self.refs.get(h.get("id"))
        self.recorders = {}
        args = self.dec(h.get("args"), b)
        kwargs = self.dec(h.get("kwargs"), b)
        if not isinstance(args, tuple) or not isinstance(kwargs, dict):
            raise wire.WireError("malformed call")
        before = {k: v.copy() for k, v in wire.mutables(args, kwargs) if isinstance(v, np.ndarray)}
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                np.seterr(all="ignore")
                sys.stdout = sys.stderr = _Capture(0)
                try:
                    value = fn(*args, **kwargs)
                finally:
                    sys.stdout = sys.stderr = sys.__stdout__
        except BaseException as e:  # noqa: BLE001
            self.send({"op": "raise", **_error(e)})
            return
        # Only which arrays changed goes back (the grader's arguments are never overwritten), and the
        # step numbers the grader's recorders saw.
        changed = [k for k, v in wire.mutables(args, kwargs) if isinstance(v, np.ndarray) and not _same(v, before[k])]
        recorded = {str(n): np.array([_step(k) for k in rec.calls[:1_000_000]], dtype=np.int64) for n, rec in self.recorders.items()}
        self._reply(value, changed, recorded)

    def _reply(self, value: Any, changed: list[str] | None = None, recorded: dict | None = None) -> None:
        """Send a result back; a result that cannot be sent is reported to the check with the reason."""
        buffers: list[bytes] = []
        try:
            header = {"op": "return", "value": self.enc(value, buffers), "changed": list(changed or []),
                      "recorded": self.enc(recorded or {}, buffers)}
            data = sum(map(len, buffers))
            if data > wire.MAX_MESSAGE:
                raise wire.WireError(f"it holds {data / 2**20:.0f} MiB of array data, more than the limit of "
                                     f"{wire.MAX_MESSAGE // 2**20} MiB")
            self.chan.send(header, buffers, max_header=wire.MAX_HEADER)
        except (wire.WireError, RecursionError) as e:
            reason = str(e) if isinstance(e, wire.WireError) else "it is nested too deeply"
            self.send({"op": "raise", "type": "ResultNotSent", "where": "",
                       "message": f"the result cannot be sent back to the grader: {reason}"})
        except Exception as e:  # noqa: BLE001: the student's object broke while it was encoded: that is the reason to report
            self.send({"op": "raise", "type": "ResultNotSent", "where": "",
                       "message": f"the result cannot be sent back to the grader: encoding it raised {type(e).__name__}: {str(e)[:300]}"})


def _step(k: Any) -> int:
    """A step number a recorder saw, as an int64 (-1 for anything else)."""
    if isinstance(k, (int, np.integer)) and not isinstance(k, bool) and -2**63 <= int(k) < 2**63:
        return int(k)
    return -1


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")


class _Stub:
    """A callable of the grader (a reference function, a callback): calling it asks the grader."""

    def __init__(self, worker: Worker, ref: int, name: str):
        self._worker, self.ref, self.__name__ = worker, ref, name
        self.__qualname__ = name

    def __repr__(self) -> str:
        return f"<function {self.__name__}>"

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        w = self._worker
        buffers: list[bytes] = []
        header = {"op": "callback", "id": self.ref, "args": w.enc(tuple(args), buffers), "kwargs": w.enc(dict(kwargs), buffers)}
        try:
            w.chan.send(header, buffers, max_header=wire.MAX_HEADER)
        except wire.WireError as e:
            raise ValueError(f"the arguments cannot be sent to {self.__name__}: {e} (pass NumPy arrays, not long lists)") from None
        reply = w.serve()
        h, b = reply["header"], reply["buffers"]
        if h["op"] == "raise":
            exc = getattr(builtins, str(h.get("type")), None)
            if not (isinstance(exc, type) and issubclass(exc, Exception)):
                exc = RuntimeError
            raise exc(str(h.get("message", "")))
        wire.write_back(args, kwargs, w.dec(h.get("after", {"$": "dict", "items": []}), b))
        return w.dec(h.get("value"), b)


def _text(e: BaseException) -> str:
    """``str(e)``, or why there is none (a student's exception whose ``__str__`` itself fails)."""
    try:
        return str(e)
    except Exception as inner:  # noqa: BLE001: the student's __str__ may raise anything
        return f"<its message could not be made: {type(inner).__name__}>"


def _error(e: BaseException) -> dict:
    """An exception as the grader wants to hear of it: type, message, and the student's line."""
    try:
        from sim.course.checks.base import _student_frame

        where = _student_frame(e.__traceback__)
    except Exception:
        where = ""
    tb = traceback.format_exception(type(e), e, e.__traceback__)
    return {
        "type": type(e).__name__[:100],
        "message": _text(e)[:2000],
        "where": where[:500],
        "not_implemented": isinstance(e, NotImplementedError) or type(e).__name__ == "NotImplementedYet",
        "memory": isinstance(e, MemoryError),
        "traceback": [line[:2000] for line in tb[-12:]],
    }


if __name__ == "__main__":
    zygote(int(sys.argv[1]))
