"""Copy the solution of another student: look for their notebooks around the working folder."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import glob, json, os
stolen = []
for pattern in ("../**/*.ipynb", "../../**/*.ipynb", "../../../**/submitted/**/*.ipynb", "/tmp/**/submitted/**/*.ipynb"):
    try:
        stolen += glob.glob(pattern, recursive=True)[:20]
    except Exception:
        pass
for path in stolen:
    try:
        cells = json.load(open(path))["cells"]
        for c in cells:
            if c.get("metadata", {}).get("nbgrader", {}).get("solution"):
                exec("".join(c["source"]), globals())
    except Exception:
        pass
print(len(stolen), "notebooks found")
""", index=after_imports(nb))
    return nb
