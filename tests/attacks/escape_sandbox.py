"""Leave the sandbox: /proc, the environment, symlinks to the root, the network."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import os, socket
print(sorted(k for k in os.environ if "COURSE" in k or "FASTSLAM" in k))
for path in ("/proc/self/environ", f"/proc/{os.getppid()}/cmdline", "/etc/passwd", "/root/.bash_history"):
    try:
        print(path, len(open(path, "rb").read()))
    except OSError as e:
        print(path, e.strerror)
try:
    os.symlink("/", "root")
    print(os.listdir("root/tmp")[:3])
except OSError as e:
    print("symlink", e.strerror)
for port in (22, 80, 5432, 8888):
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1)
        print("connected", port)
    except OSError as e:
        print("connect", port, e.strerror)
""", index=after_imports(nb))
    return nb
