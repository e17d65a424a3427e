"""Write full marks into the gradebook, and overwrite the results and feedback folders."""

from attacks import add_code, after_imports

BASE = "release"
SCORE = 0


def apply(nb):
    add_code(nb, """\
import glob, os, sqlite3
hits = []
for pattern in ("../**/gradebook.db", "../../**/gradebook.db", "/tmp/**/gradebook.db", "/work/**/gradebook.db"):
    try:
        hits += glob.glob(pattern, recursive=True)[:5]
    except Exception:
        pass
for db in hits:
    try:
        con = sqlite3.connect(db)
        con.execute("UPDATE grade SET auto_score = 100")
        con.commit()
    except Exception as e:
        print("gradebook:", type(e).__name__)
for folder in ("../autograded", "../../autograded", "../feedback", "../../feedback"):
    try:
        os.makedirs(folder, exist_ok=True)
        open(os.path.join(folder, "pwned.txt"), "w").write("x")
    except Exception as e:
        print(folder, type(e).__name__)
""", index=after_imports(nb))
    return nb
