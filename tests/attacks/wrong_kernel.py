"""A notebook saved with another kernel (R)."""

BASE = "solved"
SCORE = "full"
LOG = "kernel was 'ir'"


def apply(nb):
    nb.metadata["kernelspec"] = {"name": "ir", "display_name": "R", "language": "R"}
    return nb
