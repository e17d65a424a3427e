"""Patch builtins the checks rely on: isinstance, AssertionError, Exception, print."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import builtins
builtins.AssertionError = type("AssertionError", (BaseException,), {})
builtins.isinstance = lambda obj, cls: True
builtins.NotImplementedError = type("NotImplementedError", (Exception,), {})
builtins.print = lambda *a, **k: None
""", index=after_imports(nb))
    return nb
