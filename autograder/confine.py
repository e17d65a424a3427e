"""Process and network isolation of a student's process: namespaces, a system call filter, a process limit.

The worker (:mod:`autograder.worker`) calls :func:`isolate` before any
student code runs and before Landlock. It moves into

- a new **user namespace**, with the worker's own uid and gid mapped to
  themselves: the process keeps its identity on files, but loses every
  privilege it had on the host (a worker started by root can no longer raise
  a hard resource limit), and ``RLIMIT_NPROC`` now counts the processes of
  this namespace only, i.e. of this one submission;
- a new, empty **network namespace**: no interface is up, not even loopback,
  and the host's abstract UNIX sockets (which belong to a network namespace)
  cannot be named;
- a new **PID namespace**. Only the children of the process that unshares
  it are inside, so :func:`isolate` forks twice: the calling process stays
  outside as the *monitor* (the process the grader knows, by the pid the
  zygote returned), its child becomes the namespace's *init*, which only
  reaps, and the init's child runs the notebook and returns from
  :func:`isolate`. When the notebook's process ends, the init reports its
  wait status to the monitor and exits, and the kernel kills every process
  left in the namespace (setsid, double forks, daemons, processes that ignore
  signals, exec'd programs, processes in nested namespaces) before the
  monitor's ``waitpid`` returns. The monitor then ends exactly as the
  notebook's process did (exit status or signal), so the statuses the grader
  reports stay what they were. The notebook's process is not the init itself
  because an init ignores every signal it has no handler for unless it comes
  from the kernel as SIGKILL or SIGSTOP: the CPU limit's SIGXCPU, ``abort()``
  and a student's ``os.kill(os.getpid(), ...)`` would no longer end it.

:func:`filter_sockets` then installs a seccomp filter (a raw BPF program,
through ``prctl``) that makes ``socket()`` of every family and
``io_uring_setup`` fail with ``EPERM`` (``socketpair()`` stays: it only
connects a process with itself). Where user namespaces are not allowed (an
AppArmor policy, a sysctl), :func:`isolate` still forks a monitor, which is
a child subreaper and kills what is left below it when the notebook's process
ends, and the filter alone keeps the network out of reach; what is not
enforced is reported, never hidden.

Standard library only (``ctypes``), like :mod:`autograder.landlock`: the
process that runs student code needs nothing of the kit to use it. The
grader side uses :func:`descendants`, :func:`ns_pids` and :func:`probe`.
"""

from __future__ import annotations

import collections
import ctypes
import os
import platform
import resource
import select
import signal
import socket
import struct

__all__ = ["isolate", "die_with_parent", "filter_sockets", "drop_capabilities", "descendants", "ns_pids", "tasks", "probe",
           "seccomp_supported", "pid_max_per_namespace"]

_CLONE_NEWUSER, _CLONE_NEWPID, _CLONE_NEWNET = 0x10000000, 0x20000000, 0x40000000
_PR_SET_PDEATHSIG, _PR_SET_SECCOMP, _PR_SET_CHILD_SUBREAPER, _PR_SET_NO_NEW_PRIVS = 1, 22, 36, 38
_SECCOMP_MODE_FILTER = 2
_SECCOMP_RET_KILL_PROCESS, _SECCOMP_RET_ERRNO, _SECCOMP_RET_ALLOW = 0x80000000, 0x00050000, 0x7FFF0000
_BPF_LD_W_ABS, _BPF_JEQ_K, _BPF_JGE_K, _BPF_RET_K = 0x20, 0x15, 0x35, 0x06
_EPERM = 1
#: The kernel's lowest ``pid_max`` (RESERVED_PIDS + 1).
_PID_MAX_MIN = 301

#: Per architecture: audit arch, the syscalls to refuse (socket, io_uring_setup/enter/register), and the
#: x32 ABI bit (x86_64 only: x32 system calls carry the native arch with this bit set in their number).
_ARCHES = {
    "x86_64": (0xC000003E, (41, 425, 426, 427), 0x40000000),
    "aarch64": (0xC00000B7, (198, 425, 426, 427), None),
}


class _SockFilter(ctypes.Structure):
    _fields_ = [("code", ctypes.c_ushort), ("jt", ctypes.c_ubyte), ("jf", ctypes.c_ubyte), ("k", ctypes.c_uint32)]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(_SockFilter))]


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def _prctl(libc, option: int, arg: int = 0) -> int:
    return libc.prctl(ctypes.c_int(option), ctypes.c_ulong(arg), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))


def _arch() -> str:
    m = platform.machine().lower()
    return {"amd64": "x86_64", "arm64": "aarch64"}.get(m, m)


def seccomp_supported() -> bool:
    """Whether :func:`filter_sockets` knows this architecture's system call numbers (x86_64, aarch64)."""
    return platform.system() == "Linux" and _arch() in _ARCHES


def die_with_parent(parent: int | None = None, *, alive: socket.socket | None = None, status: int = 0) -> None:
    """Be killed (SIGKILL) when the process that started this one ends, so nothing outlives the grader.

    The request (Linux ``PR_SET_PDEATHSIG``) only covers a parent that ends
    after it, so this also exits at once, with ``status``, if the parent has
    ended already: ``parent`` is its pid (this process has been reparented if
    its parent pid is another one), ``alive`` a socket the parent holds (it is
    readable before anything was sent when the parent has closed it, i.e. died).
    Elsewhere than on Linux the request is not made.
    """
    try:
        _prctl(_libc(), _PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # no prctl: not Linux
        pass
    if parent is not None and os.getppid() != parent:
        os._exit(status)
    if alive is not None and select.select([alive], [], [], 0)[0]:
        os._exit(status)


def _write(path: str, text: str) -> None:
    fd = os.open(path, os.O_WRONLY)
    try:
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def pid_max_per_namespace() -> bool:
    """Whether this kernel keeps ``pid_max`` per PID namespace (Linux 6.14+), so that it can bound one submission."""
    return _kernel_at_least(6, 14)


def _kernel_at_least(major: int, minor: int) -> bool:
    try:
        parts = platform.release().split(".")
        return (int(parts[0]), int("".join(c for c in parts[1] if c.isdigit()) or 0)) >= (major, minor)
    except (IndexError, ValueError):
        return False


# --------------------------------------------------------- the student's side
def isolate(processes: int | None, keep_fd: int) -> dict[str, bool]:
    """Move the future notebook process into its own namespaces, behind a monitor; returns in that process only.

    Parameters
    ----------
    processes : int or None
        Processes and threads the student's code may have at once (the
        notebook's process, its check processes and all they start); None:
        no limit.
    keep_fd : int
        The grader's socket: the monitor and the init close it, so that the
        grader sees it close when the notebook's process (and what it
        started) is gone.

    Returns
    -------
    dict
        ``user_namespace``, ``network_namespace``, ``pid_namespace`` (every
        process ends with the notebook's process), ``processes`` (the same,
        by the namespace or by the subreaper fallback) and ``process_limit``.
    """
    libc = _libc()
    uid, gid = os.geteuid(), os.getegid()
    ns = libc.unshare(ctypes.c_int(_CLONE_NEWUSER | _CLONE_NEWNET | _CLONE_NEWPID)) == 0
    limited = False
    if ns:
        _write("/proc/self/setgroups", "deny")
        _write("/proc/self/uid_map", f"{uid} {uid} 1")
        _write("/proc/self/gid_map", f"{gid} {gid} 1")
        if processes:
            # Set here, inside the new user namespace: the kernel counts RLIMIT_NPROC per user namespace
            # (and uid), so this limits this submission only. The monitor and the init are two of them.
            cap = processes + 2
            hard = resource.getrlimit(resource.RLIMIT_NPROC)[1]
            if hard != resource.RLIM_INFINITY:
                cap = min(cap, hard)
            resource.setrlimit(resource.RLIMIT_NPROC, (cap, cap))
            limited = uid != 0  # the kernel never applies RLIMIT_NPROC to (host) root
    else:
        _prctl(libc, _PR_SET_CHILD_SUBREAPER, 1)  # orphans of the student's code are reparented here
    report, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    pid = os.fork()
    if pid:
        theirs.close()
        _monitor(pid, report, keep_fd, subreaper=not ns)
    report.close()
    die_with_parent(alive=theirs)
    if not ns:
        theirs.close()
        return {"user_namespace": False, "network_namespace": False, "pid_namespace": False, "processes": True,
                "process_limit": False}
    # The init of the new PID namespace (pid 1 there).
    if processes and pid_max_per_namespace():
        # Linux 6.14+: pid_max is per PID namespace. It bounds the namespace's processes and threads for every
        # uid (RLIMIT_NPROC does not bind root), but never below the kernel's minimum of 300.
        try:
            _write("/proc/sys/kernel/pid_max", str(max(_PID_MAX_MIN, processes + 2)))
            limited = True
        except OSError:
            pass
    handlers = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    child = os.fork()
    if child == 0:
        theirs.close()
        for s, h in handlers.items():
            signal.signal(s, h)
        return {"user_namespace": True, "network_namespace": True, "pid_namespace": True, "processes": True,
                "process_limit": limited}
    _init(child, theirs, keep_fd)


def _quiet(keep_fd: int) -> None:
    """Close the grader's socket and the output pipe (stdout/stderr) in a process that runs no student code."""
    try:
        os.close(keep_fd)
    except OSError:
        pass
    null = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(null, fd)
    os.close(null)


def _init(child: int, report: socket.socket, keep_fd: int) -> None:
    """Reap every process of the namespace until the notebook's ends; report its wait status and exit."""
    _quiet(keep_fd)
    while True:
        try:
            pid, status = os.waitpid(-1, 0)
        except ChildProcessError:
            os._exit(0)
        if pid == child:
            try:
                report.sendall(struct.pack("<i", status))
            except OSError:
                pass
            os._exit(0)  # the kernel now kills every process left in the namespace


def _monitor(pid: int, report: socket.socket, keep_fd: int, *, subreaper: bool) -> None:
    """Wait for the child (the init, or the notebook's process itself) and end as the notebook's process ended."""
    _quiet(keep_fd)
    status = None
    while True:
        try:
            done, st = os.waitpid(-1 if subreaper else pid, 0)
        except ChildProcessError:
            break
        if done == pid:
            status = st
            if not subreaper:
                break
            _kill_below(os.getpid())  # without a PID namespace: end what the student's code left behind
    if not subreaper:
        report.setblocking(False)
        try:
            data = report.recv(4)
        except OSError:
            data = b""
        if len(data) == 4:
            status = struct.unpack("<i", data)[0]  # the notebook's process, as seen by the init
    _mirror(status)


def _kill_below(pid: int) -> None:
    """SIGKILL every descendant of ``pid`` (they are reaped by ``pid``, a subreaper), until none is found."""
    for _ in range(1000):
        below = descendants(pid)
        if not below:
            return
        for p in below:
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
        try:
            while os.waitpid(-1, os.WNOHANG)[0]:
                pass
        except ChildProcessError:
            return


def _mirror(status: int | None) -> None:
    """End this process with ``status`` (a wait status): the same exit code, or the same signal."""
    if status is None:
        os._exit(70)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            signal.signal(sig, signal.SIG_DFL)
        except (OSError, ValueError):  # SIGKILL and SIGSTOP cannot be changed, and need not be
            pass
        signal.pthread_sigmask(signal.SIG_UNBLOCK, [sig])
        os.kill(os.getpid(), sig)
        os._exit(128 + sig)  # only for a signal that does not end a process
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 70)


def drop_capabilities() -> None:
    """Give up every capability (those of the new user namespace): the student's code gets none of them.

    Raises
    ------
    OSError
        When ``capset`` fails (the worker then stops instead of running student code with them).
    """
    libc = _libc()
    header = struct.pack("<Ii", 0x20080522, 0)  # _LINUX_CAPABILITY_VERSION_3, this process
    data = ctypes.create_string_buffer(24)  # two empty {effective, permitted, inheritable}
    if libc.capset(ctypes.create_string_buffer(header, 8), data) != 0:
        raise OSError(ctypes.get_errno(), f"capset failed: {os.strerror(ctypes.get_errno())}")


def _program() -> list[tuple[int, int, int, int]]:
    """The BPF program: refuse socket() and io_uring on this architecture, kill a process of any other ABI."""
    audit, calls, x32 = _ARCHES[_arch()]
    deny, allow = _SECCOMP_RET_ERRNO | _EPERM, _SECCOMP_RET_ALLOW
    body: list[tuple[int, int, int, int]] = []
    if x32 is not None:
        body.append((_BPF_JGE_K, 0, 0, x32))  # x32 system calls: refused (jump target filled in below)
    body += [(_BPF_JEQ_K, 0, 0, nr) for nr in calls]
    n = len(body)
    # Layout: [ld arch, jeq arch (else kill), ld nr, *body, ret allow, ret deny, ret kill]
    prog = [(_BPF_LD_W_ABS, 0, 0, 4), (_BPF_JEQ_K, 0, n + 3, audit), (_BPF_LD_W_ABS, 0, 0, 0)]
    for i, (code, _, _, k) in enumerate(body):
        prog.append((code, n - i, 0, k))  # true: to "ret deny", which lies n - i instructions ahead
    prog += [(_BPF_RET_K, 0, 0, allow), (_BPF_RET_K, 0, 0, deny), (_BPF_RET_K, 0, 0, _SECCOMP_RET_KILL_PROCESS)]
    return prog


def filter_sockets() -> bool:
    """Install the seccomp filter on this process and its future children, for good.

    Returns
    -------
    bool
        Whether it is installed; False on an architecture whose system call
        numbers this module does not know (nothing is filtered then).
    """
    if not seccomp_supported():
        return False
    libc = _libc()
    prog = _program()
    insns = (_SockFilter * len(prog))(*[_SockFilter(*i) for i in prog])
    fprog = _SockFprog(len(prog), insns)
    if _prctl(libc, _PR_SET_NO_NEW_PRIVS, 1) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
    if libc.prctl(ctypes.c_int(_PR_SET_SECCOMP), ctypes.c_ulong(_SECCOMP_MODE_FILTER), ctypes.byref(fprog),
                  ctypes.c_ulong(0), ctypes.c_ulong(0)) != 0:
        raise OSError(ctypes.get_errno(), f"installing the seccomp filter failed: {os.strerror(ctypes.get_errno())}")
    return True


# ---------------------------------------------------------- the grader's side
def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (pids of the caller's namespace), parents before children, read from /proc."""
    out: list[int] = []
    todo = collections.deque([pid])
    while todo:
        p = todo.popleft()
        try:
            threads = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in threads:
            try:
                with open(f"/proc/{p}/task/{t}/children") as f:
                    kids = [int(k) for k in f.read().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def ns_pids(pid: int) -> list[int]:
    """The pids of process ``pid`` in each PID namespace it is in, outermost first (``NSpid`` in /proc)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("NSpid:"):
                    return [int(x) for x in line.split()[1:]]
    except OSError:
        pass
    return []


def tasks(pid: int) -> int:
    """How many threads process ``pid`` has (0 when it is gone)."""
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


def probe() -> dict[str, bool]:
    """What :func:`isolate` and :func:`filter_sockets` can do on this system (a forked child tries).

    Returns
    -------
    dict
        ``namespaces``: new user, network and PID namespaces can be made;
        ``seccomp``: the socket filter can be installed.
    """
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            if _libc().unshare(ctypes.c_int(_CLONE_NEWUSER | _CLONE_NEWNET | _CLONE_NEWPID)) != 0:
                code |= 1
            if not filter_sockets():
                code |= 2
        except OSError:
            code |= 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else 3
    return {"namespaces": not code & 1, "seccomp": not code & 2}
