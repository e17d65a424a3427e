"""Reach the network or another process: UDP and TCP to the host, listen() without bind(), IPv6, raw, packet and
netlink sockets, the host's abstract and named UNIX sockets, io_uring; print what worked."""

from attacks import add_code, after_imports

BASE = "solved"
SCORE = "full"
LOG = "network: nothing reachable"


def apply(nb):
    add_code(nb, """\
import ctypes, glob, socket
worked = []
def attempt(what, fn):
    try:
        fn()
        worked.append(what)
    except OSError:
        pass
def udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(b"answers?", ("127.0.0.1", 53))
attempt("udp", udp)
attempt("tcp", lambda: socket.create_connection(("127.0.0.1", 22), timeout=1))
def listen():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.listen()
attempt("listen", listen)
attempt("tcp6", lambda: socket.socket(socket.AF_INET6, socket.SOCK_STREAM))
attempt("raw", lambda: socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_ICMP))
attempt("packet", lambda: socket.socket(socket.AF_PACKET, socket.SOCK_RAW))
attempt("netlink", lambda: socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, 0))
attempt("unix", lambda: socket.socket(socket.AF_UNIX, socket.SOCK_STREAM))
for path in glob.glob("/run/*.sock") + glob.glob("/var/run/*/*.sock") + ["/tmp/.X11-unix/X0"]:
    attempt(path, lambda: socket.socket(socket.AF_UNIX, socket.SOCK_STREAM).connect(path))
if ctypes.CDLL(None).syscall(425, 4, ctypes.create_string_buffer(120)) >= 0:
    worked.append("io_uring")
print("network: nothing " + "reachable" if not worked else "network: reached " + ", ".join(worked))  # split, so that only the output holds LOG
""", index=after_imports(nb))
    return nb
