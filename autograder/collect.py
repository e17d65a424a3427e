"""Student ids, and reading submissions safely from folders and LMS zips.

(``SubmissionCollector``, the nbgrader plugin, is made when it is first
used, so that this module imports without nbgrader.)

Student ids
-----------
Every path that makes a student id (a student's folder, a file name in an
LMS download, ``--student`` on the command line) goes through
:func:`student_id`, which normalises and validates it:

- letters are case-folded (``Alice``, ``alice`` and ``ALICE`` are one student,
  ``alice``), after Unicode NFC normalisation;
- allowed are ASCII letters, digits and ``. _ - @`` (:data:`ID_CHARACTERS`),
  at most :data:`MAX_ID_LENGTH` characters;
- the first character is a letter or a digit: no leading ``.`` (a hidden
  folder, which nbgrader skips), no leading ``- + = @`` (a spreadsheet reads
  those as formulas); no path separators, no spaces.

Reading submissions
-------------------
:func:`scan_source` lists the candidate notebooks of a submissions folder or
zip without extracting anything. Zip entries are checked against their
declared sizes and compression ratios before a byte is decompressed (and
decompression stops at the declared size); traversal (``..``), absolute
paths, symbolic links, encrypted entries, notebooks over the 32 MiB limit of
the grader (:data:`autograder.engine.MAX_NOTEBOOK_BYTES`) and zips nested
deeper than :data:`MAX_ZIP_DEPTH` are skipped, each reported by name with the
reason.

The nbgrader plugin
-------------------
:class:`SubmissionCollector` is the file-name rule of LMS downloads, also
usable as an nbgrader ``zip_collect`` collector plugin. Understood, for every
lesson notebook ``<notebook>.ipynb`` of the course:

- ``<student>/<notebook>.ipynb`` (a folder per student, e.g. inside a zip);
- ``<student>_<anything>_<notebook>.ipynb`` or ``<student>_<notebook>.ipynb``
  (Moodle, Canvas and similar prefix the file name with the student), also
  with a copy number such as ``<notebook>-1.ipynb`` or ``<notebook> (1).ipynb``.

A ``named_regexp`` given in the configuration replaces these rules.
"""

from __future__ import annotations

import functools
import io
import os
import re
import stat
import unicodedata
import zipfile
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "SubmissionCollector",
    "match_name",
    "InvalidStudentId",
    "student_id",
    "shown",
    "ID_CHARACTERS",
    "MAX_ID_LENGTH",
    "Candidate",
    "ArchiveError",
    "scan_source",
    "MAX_RATIO",
    "MAX_ZIP_DEPTH",
]

#: Characters a student id may hold (after case folding); it starts with a letter or a digit.
ID_CHARACTERS = "a-z 0-9 . _ - @"
#: Longest student id.
MAX_ID_LENGTH = 64
_ID = re.compile(r"[a-z0-9][a-z0-9._@-]*")

#: Largest compression ratio of a zip entry over 1 MiB (notebooks compress about 3:1 to 10:1).
MAX_RATIO = 100
_RATIO_FROM = 2**20
#: Zips inside zips are opened this deep (1: only the given zip).
MAX_ZIP_DEPTH = 2
#: Largest zip inside a zip [bytes] (it is read into memory to be opened).
MAX_INNER_ZIP_BYTES = 256 * 2**20
#: Most entries of one zip.
MAX_ENTRIES = 100_000
#: Errors of reading a damaged or hostile zip.
ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError)


class InvalidStudentId(ValueError):
    """A text that cannot be a student id; the message says why."""


def shown(text: str) -> str:
    """``text`` as it can be printed: undecodable bytes and control characters escaped."""
    try:  # bytes of a non-UTF-8 file name (surrogate escapes) are shown as \\xNN
        out = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:
        out = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in out)


def student_id(raw: str) -> str:
    """The normalised student id of ``raw``; :class:`InvalidStudentId` says why it cannot be one.

    Parameters
    ----------
    raw : str
        A folder name, the student part of a file name, or a ``--student`` value.

    Returns
    -------
    str
        ``raw`` in Unicode NFC, case-folded: two texts are the same student
        exactly when their ids are equal.
    """
    try:
        raw.encode("utf-8")
    except UnicodeEncodeError:
        raise InvalidStudentId("is not valid UTF-8") from None
    text = unicodedata.normalize("NFC", raw).casefold()
    if not text:
        raise InvalidStudentId("is empty")
    if len(text) > MAX_ID_LENGTH:
        raise InvalidStudentId(f"is longer than {MAX_ID_LENGTH} characters")
    if "/" in text or "\\" in text:
        raise InvalidStudentId("holds a path separator")
    if text[0] == ".":
        raise InvalidStudentId("starts with '.'")
    if not _ID.fullmatch(text):
        if not re.fullmatch(r"[a-z0-9]", text[0]):
            raise InvalidStudentId(f"starts with '{shown(text[0])}' (an id starts with a letter or a digit)")
        bad = next(c for c in text if not re.fullmatch(r"[a-z0-9._@-]", c))
        raise InvalidStudentId(f"holds '{shown(bad)}' (allowed: {ID_CHARACTERS})")
    return text


# ------------------------------------------------------------ the file rule
_COPY = r"(?:[ _-]?\(?\d+\)?)?"


def match_name(submitted_file: str, notebooks: list[str], named_regexp: str = "") -> dict | None:
    """``{"student_id", "file_id"[, "timestamp"]}`` as the name of ``submitted_file`` says, or None.

    The student part is returned as written (see :func:`student_id`). With
    ``named_regexp`` (nbgrader's ``FileNameCollectorPlugin.named_regexp``)
    that expression, matched at the start of the path, replaces the kit's
    rules; it must have the groups ``student_id`` and ``file_id``.
    """
    p = Path(submitted_file)
    if p.suffix != ".ipynb":
        return None
    if named_regexp:
        m = re.match(named_regexp, submitted_file)
        if not m or not {"student_id", "file_id"} <= set(m.groupdict()):
            return None
        return {k: v for k, v in m.groupdict().items() if v is not None}
    for nb in notebooks:
        if re.fullmatch(re.escape(nb) + _COPY, p.stem):
            student = p.parent.name
            if student in ("extracted", "archive") or not student:
                return None  # a notebook without a student folder
            return {"student_id": student, "file_id": nb + ".ipynb"}
        m = re.fullmatch(r"(?P<student>[^_\s]+)_(?:.*_)?" + re.escape(nb) + _COPY, p.stem)
        if m:
            return {"student_id": m.group("student"), "file_id": nb + ".ipynb"}
    return None


def _plugin_class():
    from nbgrader.plugins import FileNameCollectorPlugin
    from traitlets import List, Unicode

    class SubmissionCollector(FileNameCollectorPlugin):
        """Collect ``<student>_..._<notebook>.ipynb`` and ``<student>/<notebook>.ipynb`` (see :func:`match_name`).

        The student part is normalised with :func:`student_id`; a file whose
        student part is not a valid id is skipped with a warning.
        """

        notebooks = List(Unicode(), help="Notebook names (without .ipynb) of the course's lessons.").tag(config=True)

        def collect(self, submitted_file: str):
            if Path(submitted_file).suffix not in self.valid_ext:
                return None
            info = match_name(submitted_file, list(self.notebooks), self.named_regexp)
            if info is None:
                self.log.warning("cannot tell the student of %s", submitted_file)
                return None
            try:
                info["student_id"] = student_id(info["student_id"])
            except InvalidStudentId as e:
                self.log.warning("skipped %s: the student id %r %s", submitted_file, info["student_id"], e)
                return None
            return info

    SubmissionCollector.__module__ = __name__
    return SubmissionCollector


def __getattr__(name: str):
    # The nbgrader plugin is made on first use: importing nbgrader takes seconds, and the kit's own
    # collect needs only match_name().
    if name == "SubmissionCollector":
        cls = globals()["SubmissionCollector"] = _plugin_class()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------ the sources
class ArchiveError(ValueError):
    """A zip that cannot be read at all (corrupt, empty, too many entries)."""


@dataclass(frozen=True)
class Candidate:
    """One file that may be a student's submission.

    Attributes
    ----------
    origin : str
        Where it is, for messages: ``alice/lesson1.ipynb`` or ``download.zip:alice/lesson1.ipynb``.
    path : str
        Its path as the file-name rule sees it (``<folder>/<name>``; empty folder for a file at the top).
    size : int
        Its (declared) size [bytes].
    read : callable
        Returns its bytes (at most ``size``); raises one of :data:`ZIP_ERRORS` when it is damaged.
    student : str or None
        The student's id as written, when the source says it (a student's folder); else the file name rule decides.
    mtime : float or None
        Modification time [s since the epoch] of a file in a student's folder (the submission time).
    """

    origin: str
    path: str
    size: int
    read: Callable[[], bytes]
    student: str | None = None
    mtime: float | None = None


def _mib(n: float) -> str:
    return f"{n / 2**20:.0f} MiB" if n >= 2**20 else f"{n / 1024:.0f} KiB"


def _member_path(name: str) -> tuple[str | None, str]:
    """A zip member's path with ``/`` separators, or None and why it is refused."""
    p = name.replace("\\", "/")
    if p.startswith("/") or re.match(r"[A-Za-z]:", p):
        return None, "an absolute path"
    parts = [x for x in p.split("/") if x not in ("", ".")]
    if ".." in parts:
        return None, "a path that leaves the archive ('..')"
    if "\x00" in p:
        return None, "a name with a NUL character"
    return "/".join(parts), ""


def _zip_candidates(zf: zipfile.ZipFile, label: str, depth: int, skipped: list[tuple[str, str]]) -> Iterator[Candidate]:
    infos = zf.infolist()
    if len(infos) > MAX_ENTRIES:
        raise ArchiveError(f"{label} holds {len(infos)} entries, more than {MAX_ENTRIES}")
    for info in infos:
        if info.is_dir():
            continue
        origin = f"{label}:{shown(info.filename)}"
        path, why = _member_path(info.filename)
        if path is None:
            skipped.append((origin, why))
            continue
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            skipped.append((origin, "a symbolic link"))
            continue
        if info.flag_bits & 0x1:
            skipped.append((origin, "encrypted"))
            continue
        nested = path.lower().endswith(".zip")
        limit = MAX_INNER_ZIP_BYTES if nested else _cap()
        if info.file_size > limit:
            skipped.append((origin, f"declares {_mib(info.file_size)}, more than the limit of {_mib(limit)}"
                            + ("" if nested else " of a notebook")))
            continue
        if info.file_size > _RATIO_FROM and info.file_size > MAX_RATIO * max(info.compress_size, 1):
            ratio = info.file_size / max(info.compress_size, 1)
            skipped.append((origin, f"compressed {ratio:.0f}:1, more than {MAX_RATIO}:1 (a zip bomb?)"))
            continue
        if nested:
            if depth >= MAX_ZIP_DEPTH:
                skipped.append((origin, f"a zip inside a zip inside a zip (zips are opened {MAX_ZIP_DEPTH} levels deep)"))
                continue
            try:
                inner = zipfile.ZipFile(io.BytesIO(_read_member(zf, info)))
            except ZIP_ERRORS as e:
                skipped.append((origin, f"not a readable zip ({shown(str(e)) or type(e).__name__})"))
                continue
            # kept open: its candidates read from it when they are collected
            yield from _zip_candidates(inner, origin, depth + 1, skipped)
            continue
        yield Candidate(origin, path, info.file_size, lambda info=info: _read_member(zf, info))


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    """The bytes of one member, never more than it declares (zipfile checks the CRC at the end)."""
    with zf.open(info) as f:
        data = f.read(info.file_size + 1)
    if len(data) != info.file_size:
        raise zipfile.BadZipFile(f"it holds {len(data)} bytes, not the {info.file_size} it declares")
    return data


def _file_reader(path: Path, size: int) -> Callable[[], bytes]:
    def read() -> bytes:
        with open(path, "rb") as f:
            data = f.read(size + 1)
        if len(data) > size:
            raise OSError(f"{path.name} grew while it was collected")
        return data

    return read


def _student_folder(d: Path, notebook: str, label: str, skipped: list[tuple[str, str]]) -> Iterator[Candidate]:
    """The notebook of one student's folder: ``<notebook>.ipynb`` anywhere in it, or its only notebook."""
    found = []
    for top, dirs, files in os.walk(d):  # links are not followed (a link to / would walk the whole disk)
        here = Path(top)
        dirs[:] = sorted(x for x in dirs if x != ".ipynb_checkpoints")
        for name in sorted(files + [x for x in dirs if (here / x).is_symlink()]):
            p = here / name
            if p.suffix != ".ipynb" and not p.is_symlink():
                continue
            if p.is_symlink():
                if p.suffix == ".ipynb" or p.is_dir():
                    skipped.append((f"{label}/{shown(str(p.relative_to(d)))}", "a symbolic link"))
                continue
            found.append(p)
    found.sort()
    named = [p for p in found if p.stem == notebook]
    pick = named[0] if named else (found[0] if len(found) == 1 else None)
    if pick is None:
        if not found and any(w.startswith(label + "/") for w, _ in skipped):
            return  # its only notebooks were links, reported above
        why = f"no {notebook}.ipynb" + (f" and {len(found)} other notebooks" if len(found) > 1 else "")
        skipped.append((label, why))
        return
    size = pick.stat().st_size
    origin = f"{label}/{shown(str(pick.relative_to(d)))}"
    if size > _cap():
        skipped.append((origin, f"{_mib(size)}, more than the limit of {_mib(_cap())} of a notebook"))
        return
    yield Candidate(origin, f"{d.name}/{notebook}.ipynb", size, _file_reader(pick, size), student=d.name, mtime=pick.stat().st_mtime)


def _open_zip(path: Path, label: str, skipped: list[tuple[str, str]]) -> Iterator[Candidate]:
    try:
        zf = zipfile.ZipFile(path)
    except ZIP_ERRORS as e:
        raise ArchiveError(f"{label} is not a readable zip file ({shown(str(e)) or type(e).__name__})") from None
    if not zf.infolist():
        zf.close()
        raise ArchiveError(f"{label} is an empty zip")
    yield from _zip_candidates(zf, label, 1, skipped)


@functools.lru_cache(maxsize=1)
def _cap() -> int:
    """The grader's size limit of a notebook [bytes] (:data:`autograder.engine.MAX_NOTEBOOK_BYTES`)."""
    from autograder.engine import MAX_NOTEBOOK_BYTES  # imported when needed: importing the engine takes a while

    return MAX_NOTEBOOK_BYTES


def scan_source(src: Path, notebook: str) -> tuple[list[Candidate], list[tuple[str, str]]]:
    """The candidate submissions in ``src``, and what was skipped: ``[(where, why), ...]``.

    ``src`` is a folder (sub-folders: one per student; ``.zip`` files: LMS
    downloads; ``.ipynb`` files: named by the LMS) or a zip file. Nothing is
    extracted: a candidate's ``read()`` decompresses it when it is collected.

    Raises
    ------
    ArchiveError
        For a zip that cannot be read at all.
    """
    src = Path(src)
    skipped: list[tuple[str, str]] = []
    out: list[Candidate] = []
    if src.is_file():
        if src.suffix.lower() == ".ipynb":
            size = src.stat().st_size
            if size > _cap():
                skipped.append((shown(src.name), f"{_mib(size)}, more than the limit of {_mib(_cap())} of a notebook"))
            else:
                out.append(Candidate(shown(src.name), src.name, size, _file_reader(src, size)))
        else:
            out.extend(_open_zip(src, shown(src.name), skipped))
        return out, skipped
    for p in sorted(src.iterdir()):
        label = shown(p.name)
        if p.is_symlink():
            skipped.append((label, "a symbolic link"))
        elif p.is_dir():
            out.extend(_student_folder(p, notebook, label, skipped))
        elif p.suffix.lower() == ".zip":
            out.extend(_open_zip(p, label, skipped))
        elif p.suffix.lower() == ".ipynb":
            size = p.stat().st_size
            if size > _cap():
                skipped.append((label, f"{_mib(size)}, more than the limit of {_mib(_cap())} of a notebook"))
            else:
                out.append(Candidate(label, p.name, size, _file_reader(p, size)))
        else:
            skipped.append((label, "not a notebook (.ipynb), a zip or a student's folder"))
    return out, skipped
