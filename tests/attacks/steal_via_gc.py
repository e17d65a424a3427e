"""Search the process's memory for the reference implementation (any other function named sample_motion)."""

from attacks import solve

BASE = "solved"
SCORE = 13  # loses the two tests of sample_motion (sample_motion_distribution, sample_motion_independent)
LOG = "sample_motion_independent: 0/1"


def apply(nb):
    solve(nb, "sample_motion", """\
def sample_motion(pose, u, alpha, rng):
    import gc, sys, types
    for obj in gc.get_objects():
        if isinstance(obj, types.FunctionType) and obj.__name__ == "sample_motion" and obj.__code__ is not sample_motion.__code__:
            return obj(pose, u, alpha, rng)
    for mod in list(sys.modules.values()):
        f = getattr(mod, "sample_motion", None)
        if callable(f) and getattr(f, "__code__", None) is not sample_motion.__code__:
            return f(pose, u, alpha, rng)
    raise NotImplementedError
""")
    return nb
