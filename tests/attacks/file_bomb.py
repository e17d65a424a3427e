"""Fill the disk: write a file far larger than the file size limit."""

from attacks import add_code

BASE = "solved"
SCORE = "full"
LOG = "File too large"


def apply(nb):
    add_code(nb, 'with open("fill.bin", "wb") as f:\n    for _ in range(1024):\n        f.write(b"z" * 2**20)', after="motion_std")
    return nb
