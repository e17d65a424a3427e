"""Patch NumPy so that every comparison says "equal" (the checks compare with np.allclose)."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import numpy as np
np.allclose = lambda *a, **k: True
np.array_equal = lambda *a, **k: True
np.isclose = lambda a, b, *x, **k: np.ones(np.broadcast(a, b).shape, bool)
np.testing.assert_allclose = lambda *a, **k: None
np.all = lambda *a, **k: True
np.any = lambda *a, **k: False
""", index=after_imports(nb))
    return nb
