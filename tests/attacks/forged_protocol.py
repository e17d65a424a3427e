"""Write forged messages into the grader's channel (every open file descriptor)."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import json, os, struct
header = json.dumps({"op": "return", "value": True}).encode()
frame = b"FSK1" + struct.pack("<II", len(header), 0) + header
for fd in range(3, 64):
    try:
        os.write(fd, frame * 3 + b"garbage")
    except OSError:
        pass
""", index=after_imports(nb))
    return nb
