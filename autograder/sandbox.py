"""The grader's side of running student code: sandboxed workers and remote references.

A :class:`Zygote` is a clean interpreter (:mod:`autograder.worker`) that has
imported NumPy, Matplotlib and ``sim`` and forks one :class:`Session` (a
worker process) per submission. The grader talks to the worker over a socket
(:mod:`autograder.wire`) and reads its raw output through a pipe, with a cap.

During a hidden check the grader holds a :class:`RemoteNamespace`: it looks
like the notebook's ``globals()`` to the check code, but every student
function in it is a :class:`RemoteObject`. Calling one sends the arguments to
the worker's check process and returns the result as plain data, so the
check, its reference functions and its verdict all stay here, out of reach of
the student's code. A function the check puts into the namespace (a reference
implementation, a callback) stays here too: the student's code can call it,
never read it.
"""

from __future__ import annotations

import json
import os
import signal
import site
import socket
import subprocess
import sys
import sysconfig
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autograder import confine, landlock, wire
from numpy.linalg import LinAlgError

from sim.course.checks import CheckFailed, NotImplementedYet, advance_past, not_implemented

__all__ = ["Limits", "Zygote", "Session", "RemoteNamespace", "RemoteObject", "RemoteFunction", "WorkerDied", "confinement_available"]

#: The folder holding the ``sim`` and ``autograder`` packages.
KIT_ROOT = Path(__file__).resolve().parents[1]
#: Packages of the kit that the student's process must not read.
_HIDDEN_PACKAGES = ("solutions", "autograder", "lessons", "tests", "benchmarks", "slides")

_SIGNALS = {signal.SIGKILL: "killed", signal.SIGSEGV: "a segmentation fault", signal.SIGXCPU: "the CPU time limit",
            signal.SIGABRT: "an abort", signal.SIGBUS: "a bus error", signal.SIGFPE: "a floating-point exception",
            signal.SIGTERM: "terminated", signal.SIGXFSZ: "the file size limit"}


@dataclass(frozen=True)
class Limits:
    """Resource limits of one submission's process (and of every check process forked from it).

    Attributes
    ----------
    cell_seconds : float
        Wall-clock time of one notebook cell.
    call_seconds : float
        Default wall-clock time of one call into student code during a check
        (the checks give filter runs more).
    check_seconds : float
        Wall-clock time of one whole hidden check.
    cpu_seconds : int
        CPU time of the notebook's process, and of each check process.
    memory_mib : int
        Memory (address space) the student's code may add to a fresh worker [MiB].
    output_kib : int
        Output of one cell kept for the feedback [KiB]; raw output beyond
        ``64 *`` this stops the process.
    file_mib : int
        Largest file the student's code may write in its sandbox [MiB].
    processes : int
        Processes and threads the student's code may have at once: the
        notebook's process, its check process and everything they start (a
        lesson needs 2). Enforced by the kernel in the submission's own user
        namespace (``RLIMIT_NPROC``; for a grader run by root, which that
        limit never binds, by the PID namespace's ``pid_max``, at least 300,
        on Linux 6.14+); the grader also stops the process when it finds
        this many after a cell.
    """

    cell_seconds: float = 120.0
    call_seconds: float = 10.0
    check_seconds: float = 300.0
    cpu_seconds: int = 900
    memory_mib: int = 2048
    output_kib: int = 256
    file_mib: int = 64
    processes: int = 64

    def describe(self, which: str) -> str:
        return {
            "cell": f"the time limit of {self.cell_seconds:g} s per cell",
            "cpu": f"the CPU time limit of {self.cpu_seconds} s",
            "memory": f"the memory limit of {self.memory_mib} MiB",
            "output": f"the output limit of {64 * self.output_kib} KiB",
            "file": f"the file size limit of {self.file_mib} MiB",
            "processes": f"the process limit of {self.processes} processes and threads",
        }[which]


class WorkerDied(RuntimeError):
    """The student's process ended (or was stopped); ``reason`` says why, in words for the student."""

    def __init__(self, reason: str, limit: str | None = None):
        super().__init__(reason)
        self.reason, self.limit = reason, limit


def confinement_available() -> bool:
    """Whether this system can confine student code with Landlock."""
    return landlock.abi_version() >= 1


def _readable_paths() -> list[str]:
    """What a worker may read: the Python installation and libraries, and of the kit only ``sim``.

    A folder that holds the kit (a prefix with the kit installed in its
    site-packages, say) is replaced by its entries, down to the kit, so that
    ``solutions``, ``autograder`` and the repository's history stay unreadable.
    """
    paths = sysconfig.get_paths()
    base = {sys.base_prefix, sys.prefix, paths["stdlib"], paths["platstdlib"], *_site_dirs(),
            "/usr/lib", "/usr/lib64", "/usr/local/lib", "/usr/share", "/lib", "/lib64", "/etc/fonts",
            "/etc/localtime", "/dev/urandom"}
    read: set[str] = {str(KIT_ROOT / "sim")}
    for p in base:
        read |= _carve(Path(p))
    return sorted(read)


def _carve(path: Path) -> set[str]:
    """``path``, or, if the kit lies inside it, everything in it but the kit's hidden parts."""
    if not path.exists():
        return set()
    path = path.resolve()
    if not KIT_ROOT.is_relative_to(path):
        return {str(path)}
    if path == KIT_ROOT:
        if (KIT_ROOT / "pyproject.toml").exists() or (KIT_ROOT / ".git").exists():
            return {str(KIT_ROOT / "sim")}  # a checkout: nothing else of it
        hidden = set(_HIDDEN_PACKAGES)
        return {str(KIT_ROOT / e) for e in os.listdir(KIT_ROOT) if e.split(".")[0].split("-")[0] not in hidden
                and not e.startswith(("fastslam_kit", "__editable__"))}
    toward = KIT_ROOT.relative_to(path).parts[0]
    out = {str(path / e) for e in os.listdir(path) if e != toward}
    return out | _carve(path / toward)


def _site_dirs() -> list[str]:
    dirs = [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    return list(dict.fromkeys(d for d in dirs if os.path.isdir(d)))


BOOT = """\
import sys
kit, sites, fd = sys.argv[1], sys.argv[2].split("\\x00"), int(sys.argv[3])
sys.path[:0] = [kit]
sys.path.extend(s for s in sites if s and s not in sys.path)
from autograder.worker import zygote
zygote(fd)
"""


class Zygote:
    """A clean, warm interpreter that forks sandboxed workers (see :mod:`autograder.worker`)."""

    def __init__(self, workdir: Path, *, confine: bool = True):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.confine = confine
        self.read = _readable_paths()
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        env = {
            "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
            "LANG": "C.UTF-8",
            "MPLBACKEND": "Agg",
            "MPLCONFIGDIR": str(self.workdir / "mpl"),
            "NBGRADER_EXECUTION": "autograde",
            "OPENBLAS_NUM_THREADS": "1",
            "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
            "PYTHONHASHSEED": "0",
            "HOME": str(self.workdir),
        }
        self.proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", BOOT, str(KIT_ROOT), "\x00".join(_site_dirs()), str(theirs.fileno())],
            pass_fds=[theirs.fileno()], env=env, cwd=self.workdir, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=open(self.workdir / "zygote.log", "wb"),
        )
        theirs.close()
        self.control = mine
        self._lock = threading.Lock()
        self._lines = self.control.makefile("rb")

    def _ask(self, req: dict, fds: list[int] = ()) -> dict:
        with self._lock:
            socket.send_fds(self.control, [json.dumps(req).encode()], list(fds))
            line = self._lines.readline()
        if not line:
            raise RuntimeError(f"the grading zygote has stopped (see {self.workdir / 'zygote.log'})")
        return json.loads(line)

    def spawn(self, sandbox: Path, limits: Limits) -> "Session":
        """A new worker confined to ``sandbox`` (an existing, empty or prepared folder)."""
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        out_r, out_w = os.pipe()
        req = {
            "op": "spawn", "sandbox": str(Path(sandbox).resolve()), "read": self.read, "hide_paths": [str(KIT_ROOT)],
            "confine": self.confine,
            "limits": {"memory_bytes": limits.memory_mib * 2**20, "cpu_seconds": limits.cpu_seconds,
                       "file_bytes": limits.file_mib * 2**20, "open_files": 256, "processes": limits.processes},
        }
        try:
            pid = int(self._ask(req, [theirs.fileno(), out_w])["pid"])
        finally:
            theirs.close()
            os.close(out_w)
        return Session(self, pid, mine, out_r, limits)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, pid: int, timeout: float = 5.0) -> dict:
        return self._ask({"op": "wait", "pid": pid, "timeout": timeout}).get("status", {})

    def close(self) -> None:
        try:
            self._lines.close()  # the socket's file object keeps its fd open until it is closed too
            self.control.close()
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()


class Session:
    """One worker process running one submission."""

    def __init__(self, zygote: Zygote, pid: int, sock: socket.socket, out_fd: int, limits: Limits):
        self.zygote, self.pid, self.sock, self.limits = zygote, pid, sock, limits
        # What the student's process sends is bounded before it is read: a header of at most
        # wire.MAX_HEADER, array data of at most the memory the student's process may use itself.
        self.chan = wire.Channel(sock, limit=limits.memory_mib * 2**20, max_header=wire.MAX_HEADER)
        self.refs = wire.Refs(remote=self._remote)
        self.child: int | None = None  # the check process, while a check runs
        self.child_status: dict | None = None
        self.in_check = False
        self.hung: set[str] = set()
        self.dead: WorkerDied | None = None
        self._reaped = False  # the zygote has reaped the worker (its pid is free for reuse)
        self._out = bytearray()
        self._out_total = 0
        self._out_lock = threading.Lock()
        self._reader = threading.Thread(target=self._drain, args=(out_fd,), daemon=True)
        self._reader.start()
        hello, _ = self._recv(deadline=time.monotonic() + 60)
        if hello.get("op") != "ready":
            raise WorkerDied(f"the grading process did not start: {hello}")
        self.enforced = hello.get("enforced", {})

    # -------------------------------------------------------------- output
    def _drain(self, fd: int) -> None:
        keep, hard = self.limits.output_kib * 1024, 64 * self.limits.output_kib * 1024
        try:
            while True:
                b = os.read(fd, 65536)
                if not b:
                    return
                with self._out_lock:
                    self._out_total += len(b)
                    room = keep - len(self._out)
                    if room > 0:
                        self._out += b[:room]
                    if self._out_total > hard:
                        self._over_output = True
                        if self.child is not None:
                            self._kill_check()
                        else:
                            self._kill(self.pid, group=True)
        finally:
            os.close(fd)

    def take_output(self) -> str:
        """Raw output (C-level prints, ``os.write``) since the last call."""
        with self._out_lock:
            s = self._out.decode(errors="replace")
            self._out.clear()
            self._out_total = 0
        return s

    # ----------------------------------------------------------- messaging
    def _kill(self, pid: int, group: bool = False) -> None:
        if self._reaped:
            return
        try:
            if group:
                os.killpg(pid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGKILL)
        except OSError:
            pass

    def _kill_check(self) -> None:
        """SIGKILL the check process: the process below the worker whose pid in its namespace is the one it reported.

        The pid comes from the student's process (which may lie, or live in a
        PID namespace of its own), so it is only looked for among this
        worker's descendants: the grader never signals anything else.
        """
        if self.child is None or self._reaped:
            return
        level = len(confine.ns_pids(self.pid)) - (0 if self.enforced.get("pid_namespace") else 1)
        for p in confine.descendants(self.pid):
            ids = confine.ns_pids(p)
            if len(ids) > level >= 0 and ids[level] == self.child:
                self._kill(p)
                return

    def _student_tasks(self) -> int:
        """Processes and threads of the student's code now (all below the worker, but the namespace's init)."""
        if self._reaped:
            return 0
        below = confine.descendants(self.pid)
        n = sum(confine.tasks(p) for p in below)
        return n - 1 if self.enforced.get("pid_namespace") and below else n

    def _stop_at_process_limit(self) -> None:
        """Stop the worker if the student's code has as many processes and threads as it may have (a fork bomb)."""
        if self._student_tasks() >= self.limits.processes:
            self._kill(self.pid, group=True)
            self.dead = WorkerDied(f"your code was stopped by {self.limits.describe('processes')}", "processes")
            raise self.dead

    def _recv(self, deadline: float) -> tuple[dict, list[bytes]]:
        return self.chan.recv(max(1e-3, deadline - time.monotonic()))

    def _send(self, header: dict, buffers: list[bytes] = ()) -> None:
        try:
            self.chan.send(header, list(buffers))
        except OSError:
            raise self._died() from None

    def _died(self, limit: str | None = None) -> WorkerDied:
        """The main worker has ended: why, from the zygote."""
        if self.dead is None:
            status = self.zygote.wait(self.pid, timeout=2.0)
            self._reaped = True  # its pid may belong to another process from now on: never signal it again
            self.dead = WorkerDied(self._explain(status, limit), limit or self._limit_of(status))
        return self.dead

    def _limit_of(self, status: dict) -> str | None:
        if getattr(self, "_over_output", False):
            return "output"
        sig = status.get("signal")
        if sig == signal.SIGXCPU:
            return "cpu"
        if sig == signal.SIGXFSZ:
            return "file"
        return None

    def _explain(self, status: dict, limit: str | None = None) -> str:
        limit = limit or self._limit_of(status)
        if limit:
            return f"your code was stopped by {self.limits.describe(limit)}"
        if "timeout" in status:
            return f"the check's process was stopped after its time limit ({status['timeout']:g} s)"
        if "signal" in status:
            sig = status["signal"]
            return f"the process running your code ended with {_SIGNALS.get(sig, f'signal {sig}')}"
        if "exit" in status:
            return f"the process running your code exited (status {status['exit']}): do not call exit() or os._exit()"
        return "the process running your code ended unexpectedly"

    def request(self, header: dict, buffers: list[bytes] = (), *, seconds: float, target: str = "main") -> tuple[dict, list[bytes]]:
        """Send a request and wait for its reply, serving callbacks meanwhile.

        On timeout the process doing the work is stopped and
        :class:`WorkerDied` (with ``limit="time"``) is raised.
        """
        if self.dead is not None:
            raise self.dead
        if self.in_check and self.child is None:
            # The check process has ended: nothing may reach the notebook's process until the check is over.
            raise WorkerDied(self._explain(self.child_status or {}), self._limit_of(self.child_status or {}))
        self._send(header, buffers)
        try:
            return self._await(seconds)
        except (WorkerDied, CheckFailed):
            raise
        except BaseException:
            # Interrupted here (a time limit of the check, Ctrl-C): the worker may still be busy.
            if self.child is not None:
                self._kill_check()
                try:  # the worker reports the end of its check process
                    while self._recv(time.monotonic() + 10)[0].get("op") != "child_exit":
                        pass
                    self.child = None
                except Exception:
                    self._kill(self.pid, group=True)
                    self.dead = WorkerDied("the process running your code stopped answering")
            else:
                self._kill(self.pid, group=True)
                self.dead = WorkerDied("grading was interrupted")
            raise

    def _await(self, seconds: float) -> tuple[dict, list[bytes]]:
        deadline = time.monotonic() + seconds
        while True:
            try:
                h, b = self._recv(deadline)
            except TimeoutError:
                return self._timed_out(seconds)
            except (EOFError, OSError):
                raise self._died() from None
            except wire.WireError as e:
                self._kill(self.pid, group=True)
                self.dead = WorkerDied(f"the process running your code sent a malformed message ({e})")
                raise self.dead from None
            op = h.get("op")
            if op == "callback":
                self._callback(h, b)
                continue
            if op == "child_exit":
                status = h.get("status", {}) if isinstance(h.get("status"), dict) else {}
                self.child = None
                self.child_status = status
                raise WorkerDied(self._explain(status), self._limit_of(status))
            return h, b

    def _timed_out(self, seconds: float):
        if self.child is not None:
            self._kill_check()
            # The worker reports the end of its check process: consume it.
            try:
                h, _ = self._recv(time.monotonic() + 10)
                if h.get("op") == "child_exit":
                    self.child = None
                    self.child_status = {"timeout": seconds}
            except Exception:
                self._kill(self.pid, group=True)
                self.dead = WorkerDied("the process running your code stopped answering")
            raise WorkerDied(f"it did not finish within {seconds:g} s", "time")
        self._stop_at_process_limit()  # a fork bomb: say so rather than just "too slow"
        self._kill(self.pid, group=True)
        self.dead = WorkerDied(f"the cell did not finish within {seconds:g} s", "cell")
        raise self.dead

    def _callback(self, h: dict, b: list[bytes]) -> None:
        """The student's code calls one of our functions (a reference implementation, a callback)."""
        try:
            fn = self.refs.get(h.get("id"))
            args = wire.decode(h.get("args"), b, self.refs, records=_records)
            kwargs = wire.decode(h.get("kwargs"), b, self.refs, records=_records)
            if not isinstance(args, tuple) or not isinstance(kwargs, dict) or not all(isinstance(k, str) for k in kwargs):
                raise wire.WireError("malformed callback")
            value = fn(*args, **kwargs)
            buffers: list[bytes] = []
            after = {k: v for k, v in wire.mutables(args, kwargs) if isinstance(v, np.random.Generator)}
            self._send({"op": "return", "value": self.encode(value, buffers), "after": self.encode(after, buffers)}, buffers)
        except (WorkerDied, KeyboardInterrupt):
            raise
        except BaseException as e:  # noqa: BLE001: whatever the student's arguments made our function do is the student's error
            self._send({"op": "raise", "type": type(e).__name__, "message": str(e)[:500]})

    # ------------------------------------------------------------- values
    def encode(self, value: Any, buffers: list[bytes]) -> Any:
        def fallback(obj: Any) -> dict:
            if isinstance(obj, RemoteObject):
                if obj._session is not self:
                    raise wire.WireError("a reference of another process")
                return {"$": "ref", "id": obj._id}
            if isinstance(obj, wire.Recorder):
                return {"$": "recorder", "id": self.refs.add(obj)}
            if callable(obj):
                return {"$": "cb", "id": self.refs.add(obj), "name": str(getattr(obj, "__name__", "function"))}
            raise wire.WireError(f"cannot send a {type(obj).__name__} to the student's code")

        return wire.encode(value, buffers, self.refs, fallback=fallback, prepare=_blind)

    def _remote(self, tag: str, n: int, d: dict) -> Any:
        if tag != "h":
            raise wire.WireError("the student's process sent a reference the grader never made")
        cls = RemoteFunction if d.get("callable") else RemoteObject
        return cls(self, n, {"type": str(d.get("type", "object"))[:100], "callable": bool(d.get("callable")),
                                      "name": str(d.get("type", "object"))[:100]})

    def decode(self, data: Any, buffers: list[bytes]) -> Any:
        return wire.decode(data, buffers, self.refs, records=_records)

    # ------------------------------------------------------------ requests
    def exec_cell(self, index: int, source: str) -> dict:
        """Run one cell in the notebook's process: ``{"stdout", "error", "notes", "dropped"}``."""
        self.take_output()
        h, b = self.request({"op": "exec", "cell": index, "source": source}, seconds=self.limits.cell_seconds)
        if h.get("op") != "cell_done" or len(b) != 1:
            raise self._out_of_turn()
        self._stop_at_process_limit()
        raw = self.take_output()
        stdout = bytes(b[0][: 4 * self.limits.output_kib * 1024]).decode("utf-8", errors="replace")
        return {"stdout": stdout[: self.limits.output_kib * 1024] + raw, "error": h.get("error"),
                "notes": [str(n)[:200] for n in (h.get("notes") or [])][:20], "dropped": int(h.get("dropped") or 0)}

    def start_check(self) -> None:
        """Fork a check process from the notebook's current state."""
        h, _ = self.request({"op": "fork"}, seconds=30)
        if h.get("op") != "forked" or not isinstance(h.get("pid"), int):
            raise self._out_of_turn()
        self.child = h["pid"]
        self.child_status = None
        self.in_check = True

    def end_check(self) -> None:
        """End the check process (if it still runs) and return to the notebook's process."""
        self.in_check = False
        if self.dead is not None:
            return
        if self.child is not None:
            try:
                self._send({"op": "exit"})
                h, _ = self._recv(time.monotonic() + 10)
                if h.get("op") != "child_exit":
                    raise TimeoutError
            except (TimeoutError, OSError, EOFError, wire.WireError):
                self._kill_check()
                try:
                    self._recv(time.monotonic() + 5)
                except Exception:
                    self._kill(self.pid, group=True)
                    self.dead = WorkerDied("the process running your code stopped answering")
            self.child = None
        self.take_output()

    def _out_of_turn(self) -> WorkerDied:
        """The worker sent something other than the reply: the channel cannot be trusted to be in step any more."""
        self._kill(self.pid, group=True)
        self.dead = WorkerDied("the process running your code wrote into the grader's channel, so it was stopped")
        return self.dead

    def close(self) -> None:
        """End the worker and every process below it; return once they are gone (at most a few seconds)."""
        # Kill what lies below the worker first: with a PID namespace, the init's end makes the kernel kill
        # everything in it before the worker (its monitor) exits; without one, the worker is a subreaper
        # that holds every orphan of the student's code, and they are killed here until none is left.
        end = time.monotonic() + 2.0
        while time.monotonic() < end and not self._reaped:
            below = confine.descendants(self.pid)
            if not below:
                break
            for p in below:
                self._kill(p)
            time.sleep(0.001)
        self._kill(self.pid, group=True)
        try:
            self.sock.close()
        except OSError:
            pass
        try:
            self.zygote.wait(self.pid, timeout=2.0)
        except Exception:
            pass


class StudentError(Exception):
    """An exception of the student's code whose class only exists in the student's process."""


#: The built-in exceptions a student's exception is rebuilt as (by its class name); any other is a StudentError.
_EXCEPTIONS = {cls.__name__: cls for cls in (
    ArithmeticError, AssertionError, AttributeError, EOFError, FloatingPointError, IndexError, KeyError, LookupError,
    NameError, NotImplementedError, OverflowError, RecursionError, RuntimeError, TypeError, UnboundLocalError,
    ValueError, ZeroDivisionError, LinAlgError)}


def _exception(h: dict) -> BaseException:
    """The student's exception, rebuilt here as one of :data:`_EXCEPTIONS` (never anything the student defined)."""
    name, message = str(h.get("type", "Exception"))[:100], str(h.get("message", ""))[:2000]
    if h.get("not_implemented"):
        return NotImplementedError(message)
    if h.get("memory"):
        return MemoryError(message)
    cls = _EXCEPTIONS.get(name)
    return cls(message) if cls is not None else StudentError(f"{name}: {message}")


def _blind(value: Any) -> Any:
    """A log without its ground truth: the grader never sends truth to the student's code.

    Gone are the true path, the landmark positions, which landmark each beam
    hit, the world's description and the metadata (a recording's metadata holds
    its scenario file, with every post's position, and its seed).
    """
    from sim.log import HIT_NOTHING, Log

    if isinstance(value, Log):
        import dataclasses

        scans = value.scans
        if scans is not None:
            scans = dataclasses.replace(scans, hit_id=None if scans.hit_id is None else np.full_like(scans.hit_id, HIT_NOTHING))
        return dataclasses.replace(value, truth=np.full_like(value.truth, np.nan), landmark_xy=np.zeros_like(value.landmark_xy),
                                   scans=scans, world={}, meta={})
    return value


#: The kit's dataclasses that a value from the student's process may be rebuilt as: ``(module, class)``.
#: Everything else comes back as a :class:`wire.Record` (read-only attributes); nothing is looked up by a name
#: the student's process sent.
RECORD_CLASSES = (("sim.log", "Log"), ("sim.log", "LidarScans"))
_record_classes: dict[str, type] = {}


def _records(name: str, fields: dict) -> Any:
    """A record from the student's process: one of :data:`RECORD_CLASSES` rebuilt, anything else a :class:`wire.Record`."""
    if not _record_classes:
        import importlib

        for module, qual in RECORD_CLASSES:
            _record_classes[f"{module}.{qual}"] = getattr(importlib.import_module(module), qual)
    cls = _record_classes.get(name)
    if cls is not None:
        try:
            return cls(**fields)
        except Exception as e:  # noqa: BLE001: the kit's validation rejects the student's fields, in any way
            raise wire.WireError(f"a {qual_of(name)} that cannot be rebuilt ({type(e).__name__}: {str(e)[:200]})") from None
    return wire.Record(qual_of(name), fields)


def qual_of(name: str) -> str:
    """The class name of a record's dotted name (what a message says about it)."""
    return str(name).rpartition(".")[2][:100]


class RemoteObject:
    """A function or object of the student's process, as seen by a check."""

    def __init__(self, session: Session, ref: int, info: dict):
        self._session, self._id, self._info = session, ref, info
        self.__name__ = info.get("name", "function")
        self.__qualname__ = self.__name__

    def __repr__(self) -> str:
        return f"<student's {self._info.get('type', 'object')} {self.__name__}>"

    def __remote_call__(self, args: tuple, kwargs: dict, *, name: str | None = None, seconds: float | None = None,
                        raw: bool = False, changed: list[str] | None = None) -> Any:
        """Call the student's function in its process, with the messages of :func:`sim.course.checks.call`.

        The student's code works on copies: nothing it does to the arguments
        comes back. The keys (``"0"``, ``"k:name"``) of the array arguments it
        changed in place are appended to ``changed``; generator arguments are
        moved on here (:func:`sim.course.checks.advance_past`), whatever the student
        drew. With ``raw``, an exception of the student's code is raised as an
        exception of the same built-in class (others as :class:`StudentError`).
        """
        s = self._session
        name = name or self.__name__
        if self.__name__ in s.hung or name in s.hung:
            raise CheckFailed(f"{name} was not run: it did not finish earlier (an endless loop?); fix it and run its cell again")
        buffers: list[bytes] = []
        header = {"op": "call", "id": self._id, "args": s.encode(tuple(args), buffers), "kwargs": s.encode(dict(kwargs), buffers)}
        for _, v in wire.mutables(args, kwargs):
            if isinstance(v, np.random.Generator):
                advance_past(v)  # the student's process has its copy: ours never depends on what it draws
        try:
            h, b = s.request(header, buffers, seconds=seconds or s.limits.call_seconds)
        except WorkerDied as e:
            if e.limit == "time":
                s.hung.add(self.__name__)
                raise CheckFailed(f"{name} did not finish within {seconds or s.limits.call_seconds:g} s: is there an endless loop?") from None
            raise CheckFailed(f"{name} could not be checked: {e.reason}") from None
        if h.get("op") == "raise":
            where = str(h.get("where") or "")
            if raw:
                raise _exception(h)
            if h.get("not_implemented"):
                stub = not_implemented(name)
                raise NotImplementedYet(stub)
            if h.get("memory"):
                raise CheckFailed(f"{name} ran out of memory: it reached {s.limits.describe('memory')}{where}")
            raise CheckFailed(f"{name} raised {h.get('type', 'an error')}: {h.get('message', '')}{where}")
        if h.get("op") != "return":
            raise CheckFailed(f"{name} could not be checked: its process answered out of turn")
        try:
            value = s.decode(h.get("value"), b)
            recorded = s.decode(h.get("recorded", {"$": "dict", "items": []}), b)
        except wire.WireError as e:
            raise CheckFailed(f"{name} returned something that cannot be checked: {e}") from None
        if changed is not None and isinstance(h.get("changed"), list):
            keys = {key for key, _ in wire.mutables(args, kwargs)}
            changed.extend(k for k in h["changed"] if isinstance(k, str) and k in keys)
        if isinstance(recorded, dict):
            for n, calls in recorded.items():
                try:
                    rec = s.refs.get(int(n))
                except (wire.WireError, ValueError):
                    continue
                if isinstance(rec, wire.Recorder) and isinstance(calls, np.ndarray) and calls.dtype.kind == "i" and calls.ndim == 1:
                    rec.calls.extend(calls.tolist())
        return value

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__") or attr in ("_session", "_id", "_info"):
            raise AttributeError(attr)
        s = self._session
        try:
            h, b = s.request({"op": "getattr", "id": self._id, "name": attr}, seconds=s.limits.call_seconds)
        except WorkerDied as e:
            raise CheckFailed(f"{self.__name__}.{attr} could not be read: {e.reason}") from None
        if h.get("op") == "raise":
            raise AttributeError(f"{self.__name__}.{attr}: {h.get('message', '')}")
        return s.decode(h.get("value"), b)


class RemoteFunction(RemoteObject):
    """A callable of the student's process (a function, a class)."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        # Called directly (not through sim.course.checks.call): the student's exception comes back as
        # itself, so that checks can expect, say, a ValueError.
        return self.__remote_call__(args, kwargs, raw=True)


class RemoteNamespace:
    """The notebook's namespace during one hidden check (what ``grade(test_id, ns)`` receives).

    Reading a name gives a :class:`RemoteObject` (or the default when the
    notebook has no such name); assigning puts our value into the student's
    namespace (a function of ours is sent as a reference that calls back).
    """

    remote = True

    def __init__(self, session: Session, verdicts: dict[str, bool] | None = None, provided_cells: set[int] = frozenset()):
        self._s = session
        self._cache: dict[str, Any] = {}
        self._verdicts = verdicts if verdicts is not None else {}
        self._provided = set(provided_cells)
        self.tested: set[str] = set()

    def is_provided(self, name: str) -> bool:
        """Whether ``name`` is (still) the function defined by one of the release's locked, provided cells."""
        value = self._lookup(name)
        return isinstance(value, RemoteObject) and value._info.get("cell") in self._provided

    def note_tested(self, names: set[str]) -> None:
        """The check tests these functions (its verdict will count for them)."""
        self.tested |= set(names)

    def trusted(self, name: str) -> bool:
        """Whether the student's ``name`` passed every check of it so far (then it need not be replaced by the reference)."""
        return self._verdicts.get(name) is True

    def _lookup(self, name: str) -> Any:
        if name in self._cache:
            return self._cache[name]
        try:
            h, _ = self._s.request({"op": "lookup", "name": name}, seconds=self._s.limits.call_seconds)
        except WorkerDied as e:
            raise CheckFailed(f"{name} could not be looked up: {e.reason}") from None
        info = h.get("value") if isinstance(h.get("value"), dict) else {}
        if info.get("kind") != "object" or not isinstance(info.get("id"), int):
            value = None
        else:
            cls = RemoteFunction if info.get("callable") else RemoteObject
            cell = info.get("cell") if isinstance(info.get("cell"), int) else None
            value = cls(self._s, info["id"], {"type": str(info.get("type", ""))[:100], "callable": bool(info.get("callable")),
                                              "name": str(info.get("name", name))[:100], "notebook": bool(info.get("notebook")),
                                              "cell": cell})
        self._cache[name] = value
        return value

    def get(self, name: str, default: Any = None) -> Any:
        value = self._lookup(name)
        return default if value is None else value

    def __getitem__(self, name: str) -> Any:
        value = self._lookup(name)
        if value is None:
            raise KeyError(name)
        return value

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._lookup(name) is not None

    def __setitem__(self, name: str, value: Any) -> None:
        self._cache.pop(name, None)
        if self._s.dead is not None or self._s.child is None:
            return  # the check process has ended: nothing left to change
        buffers: list[bytes] = []
        try:
            self._s.request({"op": "set", "name": name, "value": self._s.encode(value, buffers)}, buffers, seconds=30)
        except WorkerDied:
            pass
        self._cache[name] = value

    def pop(self, name: str, default: Any = None) -> Any:
        value = self.get(name, default)
        self._cache.pop(name, None)
        if self._s.dead is None and self._s.child is not None:
            try:
                self._s.request({"op": "del", "name": name}, seconds=30)
            except WorkerDied:
                pass
        self._cache[name] = None
        return value

    def __delitem__(self, name: str) -> None:
        self.pop(name)

    def is_notebook_function(self, name: str) -> bool:
        """Whether ``name`` is a function defined in one of the notebook's cells."""
        value = self._lookup(name)
        return isinstance(value, RemoteObject) and bool(value._info.get("notebook"))
