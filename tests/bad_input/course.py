"""Bad inputs and faults of the ``fastslam-course`` command (see :mod:`bad_input`).

Every case is named ``course-<command>-<what>``. Cases that need a course
tree use ``ctx.course()`` (a copy of the shared lesson-1 tree, built with
synthetic logs) or a small fake tree; three cases build a tree themselves
(interrupted, or with a failing nbgrader), and the autograde interrupts grade
one submission.
"""

from __future__ import annotations

import atexit
import dataclasses
import io
import json
import os
import signal
import subprocess
import zipfile
from pathlib import Path

import pytest

from bad_input import Case, Context

CLI = "fastslam-course"
NB = "lesson1_basic_filter"
LESSON = ("--lesson", "lesson1")
COURSE = ("--course", "course")
#: What a successful collect leaves: the students' submissions.
COLLECTED = ("course/submitted/*/lesson1/*",)
_SQLITE = b"SQLite format 3\x00"


# ------------------------------------------------------------------ helpers
def _notebook(ctx: Context) -> str:
    return (ctx.course() / "release" / "lesson1" / f"{NB}.ipynb").read_text()


def _student(ctx: Context, folder: str | bytes, name: str = f"{NB}.ipynb", text: str | None = None, base: str = "subs") -> Path:
    d = Path(os.fsdecode(os.path.join(os.fsencode(ctx.tmp / base), os.fsencode(folder))))
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(_notebook(ctx) if text is None else text)
    return d


def _zip(ctx: Context, entries, name: str = "subs.zip", compression: int = zipfile.ZIP_DEFLATED) -> Path:
    """A zip of ``entries``: ``(name or ZipInfo, bytes/str, or None for the release notebook)``."""
    path = ctx.tmp / name
    with zipfile.ZipFile(path, "w", compression) as zf:
        for arc, data in entries:
            zf.writestr(arc, _notebook(ctx) if data is None else data)
    return path


def _collected(ctx: Context, *students: str, slow: bool = False) -> None:
    """Submissions already collected into the course copy; ``slow`` ones sleep in their first cell (still grading
    when a case interrupts the batch after a few seconds, however fast the machine)."""
    for s in students:
        text = None
        if slow:
            nb = json.loads(_notebook(ctx))
            nb["cells"].insert(0, {"cell_type": "code", "execution_count": None, "id": "slow-start", "metadata": {},
                                   "outputs": [], "source": "import time\ntime.sleep(120)"})
            text = json.dumps(nb)
        _student(ctx, f"{s}/lesson1", base="course/submitted", text=text)


def _collect_stalls(ctx: Context) -> None:
    """Two students; the second one's notebook is a named pipe nobody writes.

    The collect reads the first submission and then waits in reading the
    second (as it would on a stalled network file system) when the interrupt
    comes, however fast the machine; nothing may be left half-collected.
    """
    _student(ctx, "ann")
    (ctx.tmp / "subs" / "zoe").mkdir()
    os.mkfifo(ctx.tmp / "subs" / "zoe" / f"{NB}.ipynb")


def _export_stalls(ctx: Context) -> None:
    """Lesson 1 released and its grades exported once; then the record of releases is a named pipe nobody writes.

    The export reads the record early, so it waits there (as it would on a
    stalled network file system) when the interrupt comes, however fast the
    machine; the previous CSV files must come out of it unchanged.
    """
    from autograder.course import RELEASED, _record_release, export

    root = ctx.course()
    _record_release(root, ["lesson1"])
    export(root, root / "reports" / "grades.csv")
    (root / RELEASED).unlink()
    os.mkfifo(root / RELEASED)


def _read_only(path: Path) -> None:
    """Make the folder ``path`` read-only for this process's children (undone when the test run ends)."""
    if os.geteuid() == 0:  # root writes through file modes: make the folder immutable instead
        proc = subprocess.run(["chattr", "+i", str(path)], capture_output=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot make a folder read-only here (chattr: {proc.stderr.decode().strip()})")
        atexit.register(subprocess.run, ["chattr", "-i", str(path)], capture_output=True)
    else:
        path.chmod(0o555)
        atexit.register(path.chmod, 0o755)


def _fake_tree(manifest: str | None = '{"kit": "fastslam-kit", "timeout": 30, "lessons": {"lesson1": {}}}',
               gradebook: bytes | None = _SQLITE + bytes(100), marker: bool = True):
    """A small course tree ``course/`` with the given manifest text and gradebook bytes (None: absent)."""

    def setup(ctx: Context):
        root = ctx.tmp / "course"
        root.mkdir()
        if marker:
            (root / ".fastslam-course").write_text("")
        if manifest is not None:
            (root / "course.json").write_text(manifest)
        if gradebook is not None:
            (root / "gradebook.db").write_bytes(gradebook)

    return setup


def _copy(*then):
    """Setup: a copy of the shared course, then each of ``then(ctx)``."""

    def setup(ctx: Context):
        ctx.course()
        extra: list[str] = []
        for step in then:
            extra += step(ctx) or []
        return extra

    return setup


def _damage(rel: str, data: bytes | None):
    """A step: replace (``data``) or delete (None) the file ``course/<rel>`` of the copied course."""

    def step(ctx: Context):
        p = ctx.course() / rel
        if data is None:
            if p.is_dir():
                import shutil

                shutil.rmtree(p)
            else:
                p.unlink()
        else:
            p.write_bytes(data)

    return step


def _big_sparse(path: Path, size: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.truncate(size)


# ------------------------------------------------------- the command line
USAGE: list[Case] = [
    Case("course-cli-no-command", (CLI,), 2, r"required: COMMAND"),
    Case("course-cli-unknown-command", (CLI, "grade"), 2, r"invalid choice: 'grade'"),
    Case("course-build-unknown-lesson", (CLI, "build", "--lesson", "lesson9"), 2, r"invalid choice: 'lesson9'"),
    Case("course-build-unknown-log-source", (CLI, "build", "--log-source", "gazebo"), 2, r"invalid choice: 'gazebo'"),
    Case("course-collect-without-lesson", (CLI, "collect", "subs"), 2, r"--lesson"),
    Case("course-autograde-without-lesson", (CLI, "autograde"), 2, r"required: lesson"),
]

#: (option, value, message): every numeric option with a negative, zero, non-finite, non-integer and huge value.
_NUMBERS = {
    "build": [
        ("--timeout", "-5", r"--timeout: must be more than 0"),
        ("--timeout", "0", r"--timeout: must be more than 0"),
        ("--timeout", "nan", r"--timeout: expected a whole number"),
        ("--timeout", "1.5", r"--timeout: expected a whole number"),
        ("--timeout", "99999999", r"--timeout: must be more than 0 and at most 86400"),
    ],
    "autograde": [
        ("--timeout", "-1", r"--timeout: must be more than 0"),
        ("--timeout", "0", r"--timeout: must be more than 0"),
        ("--timeout", "nan", r"--timeout: expected a finite number"),
        ("--timeout", "inf", r"--timeout: expected a finite number"),
        ("--timeout", "1e12", r"--timeout: must be more than 0 and at most 86400"),
        ("--student-timeout", "0", r"--student-timeout: must be more than 0"),
        ("--student-timeout", "NaN", r"--student-timeout: expected a finite number"),
        ("--student-timeout", "ten", r"--student-timeout: expected a number, got 'ten'"),
        ("--memory", "0", r"--memory: must be more than 0"),
        ("--memory", "-512", r"--memory: must be more than 0"),
        ("--memory", "1e9", r"--memory: expected a whole number"),
        ("--memory", "99999999999", r"--memory: must be more than 0 and at most 1048576"),
        ("--cpu-seconds", "0", r"--cpu-seconds: must be more than 0"),
        ("--cpu-seconds", "99999999999", r"--cpu-seconds: must be more than 0 and at most 604800"),
        ("--jobs", "0", r"--jobs: must be more than 0"),
        ("--jobs", "-2", r"--jobs: must be more than 0"),
        ("--jobs", "100000", r"--jobs: must be more than 0 and at most 256"),
        ("--jobs", "1.5", r"--jobs: expected a whole number"),
    ],
}
_KIND = {"-5": "negative", "-1": "negative", "-2": "negative", "-512": "negative", "0": "zero", "nan": "nan", "NaN": "nan",
         "inf": "infinite", "1.5": "fraction", "1e9": "float", "ten": "text", "99999999": "huge", "1e12": "huge",
         "99999999999": "huge", "100000": "huge"}
NUMBERS: list[Case] = [
    Case(f"course-{cmd}-{opt[2:]}-{_KIND[val]}", (CLI, cmd, *(("lesson1",) if cmd == "autograde" else ()), opt, val, *COURSE), 2, msg)
    for cmd, rows in _NUMBERS.items() for opt, val, msg in rows
]


# ------------------------------------------------------------ course trees
#: (kind, setup, message): course trees that are missing, not a tree, half-built or damaged.
_TREES = [
    ("missing", None, r"course is not a built course tree \(it does not exist\)"),
    ("a-file", lambda ctx: (ctx.tmp / "course").write_text("not a folder"), r"course is a file, not a course tree"),
    ("not-a-tree", _fake_tree(manifest=None, gradebook=None, marker=False), r"course is not a built course tree \(no course.json\)"),
    ("half-built", _fake_tree(manifest=None), r"course is a half-built course tree .* --force"),
    ("manifest-not-json", _fake_tree(manifest='{"kit": "fastslam-kit", "less'), r"course.json is damaged \(not JSON"),
    ("gradebook-not-a-database", _fake_tree(gradebook=b"this is not a database\n" * 10), r"gradebook.db is not an SQLite database"),
]
_COMMANDS = {
    "release": ("release", *COURSE, "--out", "kit"),
    "collect": ("collect", "subs", *LESSON, *COURSE),
    "autograde": ("autograde", "lesson1", *COURSE),
    "feedback": ("feedback", "lesson1", *COURSE),
    "export": ("export", *COURSE, "--out", "grades.csv"),
}


def _with_subs(setup):
    def both(ctx: Context):
        if setup is not None:
            setup(ctx)
        (ctx.tmp / "subs" / "bob").mkdir(parents=True)
        (ctx.tmp / "subs" / "bob" / f"{NB}.ipynb").write_text("{}")

    return both


TREES: list[Case] = [
    Case(f"course-{cmd}-tree-{kind}", (CLI, *argv), 1, msg, setup=_with_subs(setup) if cmd == "collect" else setup)
    for cmd, argv in _COMMANDS.items() for kind, setup, msg in _TREES
] + [
    Case("course-autograde-tree-manifest-not-a-kit-manifest", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"course.json is not the manifest of a fastslam-course tree", setup=_fake_tree(manifest='["lesson1"]')),
    Case("course-autograde-tree-manifest-bad-timeout", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"course.json is damaged \(timeout 'soon'", setup=_fake_tree(manifest='{"kit": "fastslam-kit", "timeout": "soon", "lessons": {}}')),
    Case("course-autograde-tree-manifest-nan-timeout", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"course.json is damaged \(timeout nan", setup=_fake_tree(manifest='{"kit": "fastslam-kit", "timeout": NaN, "lessons": {}}')),
    Case("course-autograde-tree-gradebook-missing", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"gradebook.db is missing", setup=_fake_tree(gradebook=None)),
    Case("course-export-tree-gradebook-a-folder", (CLI, "export", *COURSE), 1,
         r"gradebook.db is a folder", setup=lambda ctx: (_fake_tree(gradebook=None)(ctx), (ctx.tmp / "course" / "gradebook.db").mkdir())),
    Case("course-release-tree-manifest-not-utf8", (CLI, "release", *COURSE, "--out", "kit"), 1,
         r"course.json is damaged", setup=_fake_tree(manifest="\udcff\udcfe{}".encode("utf-8", "surrogateescape").decode("latin-1"))),
]


# ------------------------------------------------------------------ lessons
LESSONS: list[Case] = [
    Case("course-release-unknown-lesson", (CLI, "release", *COURSE, "--out", "kit", "--lesson", "lesson1", "--lesson", "lesson9"), 1,
         r"unknown lesson 'lesson9'", setup=_copy()),
    Case("course-release-lesson-not-built", (CLI, "release", *COURSE, "--out", "kit", "--lesson", "lesson2"), 1,
         r"lesson2 are not in this course tree \(it has lesson1\)", setup=_copy()),
    Case("course-release-release-folder-missing", (CLI, "release", *COURSE, "--out", "kit"), 1,
         r"release/lesson1/lesson1_basic_filter.ipynb is missing; rebuild", setup=_copy(_damage("release/lesson1", None))),
    Case("course-collect-unknown-lesson", (CLI, "collect", "subs", "--lesson", "lesson9", *COURSE), 1, r"unknown lesson 'lesson9'",
         setup=_copy(lambda ctx: _student(ctx, "bob") and None)),
    Case("course-collect-lesson-not-built", (CLI, "collect", "subs", "--lesson", "lesson3", *COURSE), 1,
         r"lesson3 are not in this course tree", setup=_copy(lambda ctx: _student(ctx, "bob") and None)),
    Case("course-autograde-unknown-lesson", (CLI, "autograde", "lesson9", *COURSE), 1, r"unknown lesson 'lesson9'", setup=_copy()),
    Case("course-autograde-lesson-not-built", (CLI, "autograde", "lesson4", *COURSE), 1, r"lesson4 are not in this course tree",
         setup=_copy()),
    Case("course-autograde-nothing-collected", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"no submissions of lesson1 in course/submitted; run `fastslam-course collect` first", setup=_copy()),
    Case("course-autograde-unknown-student", (CLI, "autograde", "lesson1", *COURSE, "--student", "nobody"), 1,
         r"no submission of lesson1 from: nobody", setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-autograde-student-path", (CLI, "autograde", "lesson1", *COURSE, "--student", "../bob"), 1,
         r"--student '../bob' is not a student id: it holds a path separator", setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-autograde-student-dot", (CLI, "autograde", "lesson1", *COURSE, "--student", ".bob"), 1,
         r"--student '.bob' is not a student id: it starts with '.'", setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-autograde-student-empty", (CLI, "autograde", "lesson1", *COURSE, "--student", ""), 1,
         r"--student '' is not a student id: it is empty", setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-autograde-source-missing", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"source/lesson1/lesson1_basic_filter.ipynb is missing; rebuild",
         setup=_copy(lambda ctx: _collected(ctx, "bob"), _damage(f"source/lesson1/{NB}.ipynb", None))),
    Case("course-autograde-heldout-missing", (CLI, "autograde", "lesson1", *COURSE), 1,
         r"held-out data of lesson1 are missing; rebuild",
         setup=_copy(lambda ctx: _collected(ctx, "bob"), _damage("autograder_data/lesson1", None))),
    Case("course-feedback-unknown-lesson", (CLI, "feedback", "lesson9", *COURSE), 1, r"unknown lesson 'lesson9'", setup=_copy()),
    Case("course-feedback-nothing-autograded", (CLI, "feedback", "lesson1", *COURSE), 1,
         r"nothing autograded for lesson1 yet", setup=_copy()),
    Case("course-export-unknown-lesson", (CLI, "export", *COURSE, "--lesson", "lesson9"), 1, r"unknown lesson 'lesson9'",
         setup=_copy()),
    Case("course-export-lesson-not-built", (CLI, "export", *COURSE, "--lesson", "lesson2"), 1, r"lesson2 are not in this course tree",
         setup=_copy()),
]


# -------------------------------------------------------------------- build
def _fake_nbgrader(ctx: Context):
    """An ``nbgrader`` that fails, found first by the build's nbgrader runs (their working folder is the tree)."""
    pkg = ctx.tmp / "fakenb" / "nbgrader"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "__main__.py").write_text("import sys\nsys.stderr.write('nbgrader: a simulated failure\\n')\nsys.exit(1)\n")


BUILD: list[Case] = [
    Case("course-build-out-a-file", (CLI, "build", "--out", "notes.txt", "--lesson", "lesson1"), 1,
         r"notes.txt is a file; --out names the folder", setup=lambda ctx: (ctx.tmp / "notes.txt").write_text("mine")),
    Case("course-build-out-under-a-file", (CLI, "build", "--out", "notes.txt/course", "--lesson", "lesson1"), 1,
         r"--out notes.txt/course cannot be made: .*notes.txt is a file", setup=lambda ctx: (ctx.tmp / "notes.txt").write_text("mine")),
    Case("course-build-out-foreign-folder", (CLI, "build", "--out", "mine", "--lesson", "lesson1"), 1,
         r"mine exists and is not a course tree made by `fastslam-course build`",
         setup=lambda ctx: (ctx.tmp / "mine").mkdir() or (ctx.tmp / "mine" / "thesis.tex").write_text("chapter 1")),
    Case("course-build-force-foreign-folder", (CLI, "build", "--out", "mine", "--lesson", "lesson1", "--force"), 1,
         r"mine exists and is not a course tree made by `fastslam-course build` \(no .fastslam-course\)",
         setup=lambda ctx: (ctx.tmp / "mine").mkdir() or (ctx.tmp / "mine" / "thesis.tex").write_text("chapter 1")),
    Case("course-build-existing-without-force", (CLI, "build", "--out", "course", "--lesson", "lesson1"), 1,
         r"course already holds a built course; pass --force", setup=_copy()),
    Case("course-build-half-built-without-force", (CLI, "build", "--out", "course", "--lesson", "lesson1"), 1,
         r"course is a half-built course tree .*; pass --force to rebuild it", setup=_copy(_damage("course.json", None))),
    Case("course-build-force-into-submitted", (CLI, "build", "--out", "course/submitted", "--force", "--lesson", "lesson1"), 1,
         r"course/submitted is inside the course tree .*course; choose an --out outside it",
         setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-build-inside-tree", (CLI, "build", "--out", "course/another", "--lesson", "lesson1"), 1,
         r"course/another is inside the course tree", setup=_copy()),
    Case("course-build-out-read-only", (CLI, "build", "--out", "locked/course", "--lesson", "lesson1"), 1,
         r"--out locked/course cannot be written: .*locked is not writable",
         setup=lambda ctx: (ctx.tmp / "locked").mkdir() or _read_only(ctx.tmp / "locked")),
    Case("course-build-interrupted", (CLI, "build", "--out", "new", "--lesson", "lesson1", "--log-source", "synthetic"), 130,
         r"build: interrupted; a new course tree was removed", signal=(6.0, signal.SIGINT)),
    Case("course-build-terminated", (CLI, "build", "--out", "parent/new", "--lesson", "lesson1", "--log-source", "synthetic"), 130,
         r"build: interrupted", signal=(6.0, signal.SIGTERM)),
    Case("course-build-nbgrader-fails-leaves-nothing", (CLI, "build", "--out", "tree", "--lesson", "lesson1", "--log-source", "synthetic"),
         1, r"build: nbgrader generate_assignment lesson1 failed \(exit 1\); its last output is above",
         setup=_fake_nbgrader, env={"PYTHONPATH": "../fakenb"}, timeout=300),
]


# ------------------------------------------------------------------ release
def _bundle(ctx: Context):
    """A student bundle ``kit/`` and ``kit.zip`` made by the kit (its marker)."""
    d = ctx.tmp / "kit"
    d.mkdir()
    (d / "fastslam-bundle.json").write_text(json.dumps({"kit": "fastslam-student-kit"}))
    with zipfile.ZipFile(ctx.tmp / "kit.zip", "w") as zf:
        zf.writestr("kit/fastslam-bundle.json", json.dumps({"kit": "fastslam-student-kit"}))


RELEASE: list[Case] = [
    Case("course-release-force-out-is-course", (CLI, "release", *COURSE, "--out", "course", "--force"), 1,
         r"--out course is in or around the course tree course", setup=_copy(lambda ctx: _collected(ctx, "alice"))),
    Case("course-release-force-out-in-submitted", (CLI, "release", *COURSE, "--out", "course/submitted", "--force"), 1,
         r"--out course/submitted is in or around the course tree", setup=_copy(lambda ctx: _collected(ctx, "alice"))),
    Case("course-release-force-out-around-course", (CLI, "release", *COURSE, "--out", ".", "--force"), 1,
         r"--out \. is in or around the course tree", setup=_copy()),
    Case("course-release-force-out-a-file", (CLI, "release", *COURSE, "--out", "notes.txt", "--force"), 1,
         r"notes.txt is a file; --out names the bundle's folder",
         setup=_copy(lambda ctx: (ctx.tmp / "notes.txt").write_text("mine") and None)),
    Case("course-release-out-under-a-file", (CLI, "release", *COURSE, "--out", "notes.txt/kit"), 1,
         r"--out notes.txt/kit cannot be made: .*notes.txt is a file",
         setup=_copy(lambda ctx: (ctx.tmp / "notes.txt").write_text("mine") and None)),
    Case("course-release-out-names-zip", (CLI, "release", *COURSE, "--out", "kit.zip"), 1,
         r"--out names the bundle's folder .*give kit, not kit.zip", setup=_copy()),
    Case("course-release-exists-without-force", (CLI, "release", *COURSE, "--out", "kit"), 1,
         r"kit \(or kit.zip\) exists; pass --force", setup=_copy(_bundle)),
    Case("course-release-force-foreign-folder", (CLI, "release", *COURSE, "--out", "mine", "--force"), 1,
         r"mine exists and is not a student bundle made by `fastslam-course release`",
         setup=_copy(lambda ctx: (ctx.tmp / "mine").mkdir() or (ctx.tmp / "mine" / "notes.md").write_text("mine") and None)),
    Case("course-release-force-foreign-zip", (CLI, "release", *COURSE, "--out", "kit", "--force"), 1,
         r"kit.zip exists and is not the zip of a student bundle",
         setup=_copy(lambda ctx: _zip(ctx, [("photos/cat.jpg", b"\xff\xd8")], name="kit.zip") and None)),
    Case("course-release-zip-path-a-folder", (CLI, "release", *COURSE, "--out", "kit", "--force"), 1,
         r"kit.zip is in the way of the bundle's zip", setup=_copy(lambda ctx: (ctx.tmp / "kit.zip").mkdir())),
    Case("course-release-out-read-only", (CLI, "release", *COURSE, "--out", "locked/kit"), 1,
         r"--out locked/kit cannot be written: .*locked is not writable",
         setup=_copy(lambda ctx: (ctx.tmp / "locked").mkdir() or _read_only(ctx.tmp / "locked"))),
    Case("course-release-with-handouts-lesson-missing", (CLI, "release", *COURSE, "--out", "kit", "--lesson", "lesson3",
                                                       "--with-handouts"), 1, r"lesson3 are not in this course tree", setup=_copy()),
]


# ------------------------------------------------------------------ collect
def _entries(*entries, name: str = "subs.zip", compression: int = zipfile.ZIP_DEFLATED):
    """Setup: the course, and a zip of ``entries`` (see :func:`_zip`)."""

    def setup(ctx: Context):
        ctx.course()
        _zip(ctx, entries, name=name, compression=compression)

    return setup


def _symlink_entry(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.external_attr = 0o120777 << 16
    return info


def _encrypted(ctx: Context) -> None:
    """``subs.zip`` with a good entry and one marked encrypted (bit 0 of its flags, in both of its headers)."""
    path = _zip(ctx, [_GOOD, (f"enc_1_{NB}.ipynb", b"\x00" * 64)], compression=zipfile.ZIP_STORED)
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(f"enc_1_{NB}.ipynb")
    raw[info.header_offset + 6] |= 0x1  # local file header: general purpose flags at offset 6
    central = raw.index(b"PK\x01\x02", raw.index(b"PK\x01\x02") + 4)  # the second entry's central header
    raw[central + 8] |= 0x1  # central directory header: flags at offset 8
    path.write_bytes(bytes(raw))


def _bomb(ctx: Context, name: str, size: int, entry: str = f"eve_1_{NB}.ipynb", good: bool = False) -> Path:
    """A zip holding ``size`` bytes of spaces, compressed (about 1000:1); with ``good``, first a good submission."""
    path = ctx.tmp / name
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        if good:
            zf.writestr(_GOOD[0], _notebook(ctx))
        with zf.open(entry, "w", force_zip64=size > 2**31) as f:
            chunk = b" " * 2**22
            for _ in range(size // len(chunk)):
                f.write(chunk)
    return path


def _nested(ctx: Context, depth: int, inner: bytes | None = None) -> None:
    """``subs.zip`` holding a zip holding ... (``depth`` zips) with one student's notebook at the bottom."""
    data = inner
    if data is None:
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr(f"zoe_1_{NB}.ipynb", _notebook(ctx))
        data = buf.getvalue()
    for level in range(depth - 1):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr(f"level{level}.zip", data)
        data = buf.getvalue()
    (ctx.tmp / "subs.zip").write_bytes(data)


def _bad_crc(ctx: Context) -> None:
    path = _zip(ctx, [(f"bob_1_{NB}.ipynb", None)], compression=zipfile.ZIP_STORED)
    raw = bytearray(path.read_bytes())
    i = raw.index(b'"cells"')
    raw[i + 1] = ord("C")  # one byte of the stored notebook changed: its CRC no longer matches
    path.write_bytes(bytes(raw))


_GOOD = (f"bob_1_{NB}.ipynb", None)
_COLLECT = (CLI, "collect", "subs.zip", *LESSON, *COURSE)
_COLLECT_DIR = (CLI, "collect", "subs", *LESSON, *COURSE)

COLLECT: list[Case] = [
    # where the submissions are
    Case("course-collect-submissions-missing", _COLLECT_DIR, 1, r"no submissions at subs", setup=_copy()),
    Case("course-collect-submissions-empty-folder", _COLLECT_DIR, 1, r"subs is an empty folder",
         setup=_copy(lambda ctx: (ctx.tmp / "subs").mkdir())),
    Case("course-collect-empty-student-folders", _COLLECT_DIR, 1,
         r"found no submission of lesson1 in subs \(2 entries skipped, listed above\)",
         setup=_copy(lambda ctx: [(ctx.tmp / "subs" / s).mkdir(parents=True) for s in ("ann", "ben")] and None)),
    Case("course-collect-not-a-zip", (CLI, "collect", "notes.txt", *LESSON, *COURSE), 1, r"notes.txt is neither a zip nor a notebook",
         setup=_copy(lambda ctx: (ctx.tmp / "notes.txt").write_text("hello") and None)),
    Case("course-collect-inside-course-tree", (CLI, "collect", "course/submitted", *LESSON, *COURSE), 1,
         r"course/submitted is inside the course tree course", setup=_copy(lambda ctx: _collected(ctx, "bob"))),
    Case("course-collect-course-inside-submissions", (CLI, "collect", ".", *LESSON, *COURSE), 1,
         r"the course tree course is inside \.", setup=_copy(lambda ctx: _student(ctx, "bob", base=".") and None)),
    Case("course-collect-course-read-only", _COLLECT_DIR, 1, r"the course tree's folder .*submitted cannot be written",
         setup=_copy(lambda ctx: _student(ctx, "bob") and None, lambda ctx: _read_only(ctx.tmp / "course"))),
    # broken zips
    Case("course-collect-empty-zip", _COLLECT, 1, r"subs.zip is an empty zip", setup=_entries()),
    Case("course-collect-corrupt-zip", _COLLECT, 1, r"subs.zip is not a readable zip file",
         setup=_copy(lambda ctx: (ctx.tmp / "subs.zip").write_bytes(b"PK\x03\x04 garbage " * 50) and None)),
    Case("course-collect-truncated-zip", _COLLECT, 1, r"subs.zip is not a readable zip file",
         setup=_copy(lambda ctx: _zip(ctx, [_GOOD]) and (ctx.tmp / "subs.zip").write_bytes((ctx.tmp / "subs.zip").read_bytes()[:5000])
                     and None)),
    Case("course-collect-bad-crc", _COLLECT, 1, r"found no readable submission of lesson1 in subs.zip",
         setup=_copy(_bad_crc)),
    # entries that are skipped, each by name, while the good one is collected
    Case("course-collect-zip-traversal", _COLLECT, 0, r"skipped subs.zip:\.\./\.\./carol_1_lesson1_basic_filter.ipynb: a path that leaves",
         setup=_entries(_GOOD, (f"../../carol_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-traversal-backslash", _COLLECT, 0, r"skipped subs.zip:.*carol.*: a path that leaves the archive",
         setup=_entries(_GOOD, (f"..\\..\\carol_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-absolute-path", _COLLECT, 0, r"skipped subs.zip:/tmp/dave_1_lesson1_basic_filter.ipynb: an absolute path",
         setup=_entries(_GOOD, (f"/tmp/dave_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-drive-path", _COLLECT, 0, r"skipped subs.zip:C:/.*: an absolute path",
         setup=_entries(_GOOD, (f"C:/Users/dave_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-symlink", _COLLECT, 0, r"skipped subs.zip:link_1_lesson1_basic_filter.ipynb: a symbolic link",
         setup=_entries(_GOOD, (_symlink_entry(f"link_1_{NB}.ipynb"), "/etc/passwd")), creates=COLLECTED),
    Case("course-collect-zip-encrypted", _COLLECT, 0, r"skipped subs.zip:enc_1_lesson1_basic_filter.ipynb: encrypted",
         setup=_copy(_encrypted), creates=COLLECTED),
    Case("course-collect-zip-not-a-notebook", _COLLECT, 0, r"skipped subs.zip:readme.txt: not named as a submission",
         setup=_entries(_GOOD, ("readme.txt", "hello")), creates=COLLECTED),
    Case("course-collect-zip-notebook-without-student", _COLLECT, 0, r"skipped subs.zip:lesson1_basic_filter.ipynb: not named as a submission",
         setup=_entries(_GOOD, (f"{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-other-lesson", _COLLECT, 0, r"skipped subs.zip:amy_1_lesson3_data_association.ipynb: a notebook of another lesson",
         setup=_entries(_GOOD, ("amy_1_lesson3_data_association.ipynb", None)), creates=COLLECTED),
    # zip bombs
    Case("course-collect-zip-bomb-1gib", (CLI, "collect", "bomb.zip", *LESSON, *COURSE), 1,
         r"found no submission of lesson1 in bomb.zip \(1 entry skipped", setup=_copy(lambda ctx: _bomb(ctx, "bomb.zip", 2**30) and None),
         timeout=240),
    Case("course-collect-zip-declared-over-cap", _COLLECT, 0,
         r"skipped subs.zip:big_1_lesson1_basic_filter.ipynb: declares 40 MiB, more than the limit of 32 MiB",
         setup=_copy(lambda ctx: _bomb(ctx, "subs.zip", 40 * 2**20, entry=f"big_1_{NB}.ipynb", good=True) and None), creates=COLLECTED),
    Case("course-collect-zip-ratio", _COLLECT, 0, r"skipped subs.zip:eve_1_lesson1_basic_filter.ipynb: compressed \d+:1, more than 100:1",
         setup=_entries(_GOOD, (f"eve_1_{NB}.ipynb", b" " * (20 * 2**20))), creates=COLLECTED),
    Case("course-collect-zip-nested-bomb", _COLLECT, 1, r"found no submission of lesson1 in subs.zip \(1 entry skipped",
         setup=_copy(lambda ctx: _nested(ctx, 2, inner=_bomb(ctx, "inner.zip", 40 * 2**20).read_bytes()),
                     lambda ctx: (ctx.tmp / "inner.zip").unlink())),
    Case("course-collect-zip-nested-too-deep", _COLLECT, 1, r"found no submission of lesson1 in subs.zip \(1 entry skipped",
         setup=_copy(lambda ctx: _nested(ctx, 3))),
    Case("course-collect-zip-nested-corrupt", _COLLECT, 0, r"skipped subs.zip:inner.zip: not a readable zip",
         setup=_entries(_GOOD, ("inner.zip", b"PK\x03\x04 not really")), creates=COLLECTED),
    # notebooks over the grader's limit
    Case("course-collect-folder-notebook-over-cap", _COLLECT_DIR, 0, r"skipped huge/lesson1_basic_filter.ipynb: 33 MiB, more than the limit of 32 MiB",
         setup=_copy(lambda ctx: _student(ctx, "bob") and None, lambda ctx: _big_sparse(ctx.tmp / "subs" / "huge" / f"{NB}.ipynb", 33 * 2**20)),
         creates=COLLECTED),
    Case("course-collect-lms-notebook-over-cap", (CLI, "collect", f"huge_1_{NB}.ipynb", *LESSON, *COURSE), 1,
         r"found no submission of lesson1 in huge_1_lesson1_basic_filter.ipynb \(1 entry skipped",
         setup=_copy(lambda ctx: _big_sparse(ctx.tmp / f"huge_1_{NB}.ipynb", 40 * 2**20))),
    # student ids
    Case("course-collect-zip-case-duplicates", _COLLECT, 1,
         r"subs.zip:Alice_1_lesson1_basic_filter.ipynb and subs.zip:alice_2_lesson1_basic_filter.ipynb and "
         r"subs.zip:ALICE_3_lesson1_basic_filter.ipynb are all student 'alice'",
         setup=_entries((f"Alice_1_{NB}.ipynb", None), (f"alice_2_{NB}.ipynb", None), (f"ALICE_3_{NB}.ipynb", None))),
    Case("course-collect-folder-case-duplicates", _COLLECT_DIR, 1, r"Carol/lesson1_basic_filter.ipynb and carol/lesson1_basic_filter.ipynb are all student 'carol'",
         setup=_copy(lambda ctx: _student(ctx, "Carol") and _student(ctx, "carol") and None)),
    Case("course-collect-folder-and-zip-duplicates", _COLLECT_DIR, 1, r"Bob/lesson1_basic_filter.ipynb and more.zip:bob_1_lesson1_basic_filter.ipynb are all student 'bob'",
         setup=_copy(lambda ctx: _student(ctx, "Bob") and None, lambda ctx: _zip(ctx, [_GOOD], name="subs/more.zip") and None)),
    Case("course-collect-zip-copies-of-one-student", _COLLECT, 1, r"are all student 'bob'",
         setup=_entries((f"bob/{NB}.ipynb", None), (f"bob/{NB} (1).ipynb", None))),
    Case("course-collect-zip-formula-id", _COLLECT, 0, r"skipped subs.zip:=1\+1_1_lesson1_basic_filter.ipynb: the student id '=1\+1' starts with '='",
         setup=_entries(_GOOD, (f"=1+1_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-at-id", _COLLECT, 0, r"the student id '@sum' starts with '@'",
         setup=_entries(_GOOD, (f"@sum_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-zip-dot-id", _COLLECT, 0, r"skipped subs.zip:.hidden_1_lesson1_basic_filter.ipynb: the student id '.hidden' starts with '.'",
         setup=_entries(_GOOD, (f".hidden_1_{NB}.ipynb", None)), creates=COLLECTED),
    Case("course-collect-folder-dot-id", _COLLECT_DIR, 0, r"skipped .eve/lesson1_basic_filter.ipynb: the student id '.eve' starts with '.'",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, ".eve") and None), creates=COLLECTED),
    Case("course-collect-folder-plus-id", _COLLECT_DIR, 0, r"the student id '\+cmd' starts with '\+'",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, "+cmd") and None), creates=COLLECTED),
    Case("course-collect-folder-space-id", _COLLECT_DIR, 0, r"the student id 'ann smith' holds ' '",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, "ann smith") and None), creates=COLLECTED),
    Case("course-collect-folder-long-id", _COLLECT_DIR, 0, r"is longer than 64 characters",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, "x" * 70) and None), creates=COLLECTED),
    Case("course-collect-folder-non-utf8-id", _COLLECT_DIR, 0, r"skipped jos\\xe9/lesson1_basic_filter.ipynb: the student id 'jos\\xe9' is not valid UTF-8",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, b"jos\xe9") and None), creates=COLLECTED),
    Case("course-collect-zip-non-ascii-id", _COLLECT, 0, r"the student id 'josé' holds 'é'",
         setup=_entries(_GOOD, (f"josé_1_{NB}.ipynb", None)), creates=COLLECTED),
    # what is in the student folders
    Case("course-collect-folder-symlinked-notebook", _COLLECT_DIR, 0, r"skipped mal/lesson1_basic_filter.ipynb: a symbolic link",
         setup=_copy(lambda ctx: _student(ctx, "bob") and None, lambda ctx: (ctx.tmp / "subs" / "mal").mkdir(),
                     lambda ctx: (ctx.tmp / "subs" / "mal" / f"{NB}.ipynb").symlink_to("/etc/hostname")),
         creates=COLLECTED),
    Case("course-collect-folder-symlinked-student", _COLLECT_DIR, 0, r"skipped mal: a symbolic link",
         setup=_copy(lambda ctx: _student(ctx, "bob") and None, lambda ctx: (ctx.tmp / "subs" / "mal").symlink_to("/etc")),
         creates=COLLECTED),
    Case("course-collect-folder-two-other-notebooks", _COLLECT_DIR, 0, r"skipped kim: no lesson1_basic_filter.ipynb and 2 other notebooks",
         setup=_copy(lambda ctx: _student(ctx, "bob") and _student(ctx, "kim", "a.ipynb") and _student(ctx, "kim", "b.ipynb") and None),
         creates=COLLECTED),
    Case("course-collect-folder-stray-file", _COLLECT_DIR, 0, r"skipped notes.txt: not a notebook \(.ipynb\), a zip or a student's folder",
         setup=_copy(lambda ctx: _student(ctx, "bob") and (ctx.tmp / "subs" / "notes.txt").write_text("x") and None), creates=COLLECTED),
    # collected before
    Case("course-collect-again-without-force", _COLLECT_DIR, 1,
         r"every submission in subs \(1\) was collected before; pass --force to replace them",
         setup=_copy(lambda ctx: _collected(ctx, "bob"), lambda ctx: _student(ctx, "bob") and None)),
    Case("course-collect-again-partly", _COLLECT_DIR, 0, r"skipped bob/lesson1_basic_filter.ipynb: bob was collected before \(--force replaces it\)",
         setup=_copy(lambda ctx: _collected(ctx, "bob"), lambda ctx: _student(ctx, "bob") and _student(ctx, "newbie") and None),
         creates=COLLECTED),
    Case("course-collect-interrupted", _COLLECT_DIR, 130, r"collect: interrupted",
         setup=_copy(_collect_stalls), signal=(1.0, signal.SIGINT)),
]


# ---------------------------------------------------------------- autograde
AUTOGRADE: list[Case] = [
    Case("course-autograde-dot-folder-not-graded", (CLI, "autograde", "lesson1", *COURSE, "--no-sandbox"), 3,
         r"could not grade 1 of 1 submission\(s\): \.eve", setup=_copy(lambda ctx: _collected(ctx, ".eve"))),
    Case("course-autograde-uppercase-folder-not-graded", (CLI, "autograde", "lesson1", *COURSE, "--no-sandbox"), 3,
         r"could not grade 1 of 1 submission\(s\): Alice", setup=_copy(lambda ctx: _collected(ctx, "Alice"))),
    Case("course-autograde-course-read-only", (CLI, "autograde", "lesson1", *COURSE, "--no-sandbox"), 1,
         r"the course tree's folder .*reports cannot be written",
         setup=_copy(lambda ctx: _collected(ctx, "bob"), lambda ctx: _read_only(ctx.tmp / "course"))),
    Case("course-autograde-interrupted", (CLI, "autograde", "lesson1", *COURSE, "--no-sandbox"), 130,
         r"autograde: interrupted; what finished is kept; run the same command again to resume",
         setup=_copy(lambda ctx: _collected(ctx, "bob", slow=True)), signal=(6.0, signal.SIGINT)),
    Case("course-autograde-terminated", (CLI, "autograde", "lesson1", *COURSE, "--no-sandbox"), 130,
         r"autograde: interrupted", setup=_copy(lambda ctx: _collected(ctx, "bob", slow=True)), signal=(6.0, signal.SIGTERM)),
]


# ------------------------------------------------------------------- export
EXPORT: list[Case] = [
    Case("course-export-out-a-folder", (CLI, "export", *COURSE, "--out", "grades"), 1, r"grades is a folder; --out names the CSV file",
         setup=_copy(lambda ctx: (ctx.tmp / "grades").mkdir())),
    Case("course-export-out-under-a-file", (CLI, "export", *COURSE, "--out", "notes.txt/grades.csv"), 1,
         r"--out notes.txt/grades.csv cannot be made: .*notes.txt is a file",
         setup=_copy(lambda ctx: (ctx.tmp / "notes.txt").write_text("mine") and None)),
    Case("course-export-out-read-only", (CLI, "export", *COURSE, "--out", "locked/grades.csv"), 1,
         r"--out locked/grades.csv cannot be written: .*locked is not writable",
         setup=_copy(lambda ctx: (ctx.tmp / "locked").mkdir() or _read_only(ctx.tmp / "locked"))),
    Case("course-export-exists-without-force", (CLI, "export", *COURSE, "--out", "grades.csv"), 1, r"grades.csv exists; pass --force",
         setup=_copy(lambda ctx: (ctx.tmp / "grades.csv").write_text("assignment,duedate,timestamp,student_id\n") and None)),
    Case("course-export-force-foreign-file", (CLI, "export", *COURSE, "--out", "budget.csv", "--force"), 1,
         r"budget.csv exists and is not a grades CSV written by `fastslam-course export`",
         setup=_copy(lambda ctx: (ctx.tmp / "budget.csv").write_text("item,cost\nrobot,1000\n") and None)),
    Case("course-export-force-foreign-by-task", (CLI, "export", *COURSE, "--out", "grades.csv", "--force"), 1,
         r"grades_by_task.csv exists and is not a grades CSV",
         setup=_copy(lambda ctx: (ctx.tmp / "grades_by_task.csv").write_text("my notes\n") and None)),
    Case("course-export-force-onto-gradebook", (CLI, "export", *COURSE, "--out", "course/gradebook.db", "--force"), 1,
         r"--out course/gradebook.db is inside the course tree course, outside its reports/ folder", setup=_copy()),
    Case("course-export-into-submitted", (CLI, "export", *COURSE, "--out", "course/submitted/grades.csv"), 1,
         r"is inside the course tree course, outside its reports/ folder", setup=_copy()),
    Case("course-export-out-names-no-file", (CLI, "export", *COURSE, "--out", ".."), 1, r"--out \.\. names no file", setup=_copy()),
    Case("course-export-interrupted", (CLI, "export", *COURSE, "--force"), 130, r"export: interrupted; the previous CSV files are kept",
         setup=_copy(_export_stalls), signal=(2.5, signal.SIGINT)),
]

def _extra_only(setup):
    """A setup that returns what ``setup`` returns only when it is a list of words (the lambdas above return anything)."""

    def run(ctx: Context):
        extra = setup(ctx)
        return extra if isinstance(extra, list) else None

    return run


CASES: list[Case] = [dataclasses.replace(c, setup=_extra_only(c.setup)) if c.setup is not None else c
                     for c in (*USAGE, *NUMBERS, *TREES, *LESSONS, *BUILD, *RELEASE, *COLLECT, *AUTOGRADE, *EXPORT)]
