"""nbgrader ``zip_collect`` plugin: student ids from the file names of LMS downloads.

Understood, for every lesson notebook ``<notebook>.ipynb`` of the course:

- ``<student>/<notebook>.ipynb`` (a folder per student, e.g. inside a zip);
- ``<student>_<anything>_<notebook>.ipynb`` or ``<student>_<notebook>.ipynb``
  (Moodle, Canvas and similar prefix the file name with the student), also
  with a copy number such as ``<notebook>-1.ipynb`` or ``<notebook> (1).ipynb``.

A ``named_regexp`` given in the configuration replaces these rules.
"""

from __future__ import annotations

import re
from pathlib import Path

from nbgrader.plugins import FileNameCollectorPlugin
from traitlets import List, Unicode

__all__ = ["SubmissionCollector"]


class SubmissionCollector(FileNameCollectorPlugin):
    """Collect ``<student>_..._<notebook>.ipynb`` and ``<student>/<notebook>.ipynb``."""

    notebooks = List(Unicode(), help="Notebook names (without .ipynb) of the course's lessons.").tag(config=True)

    def collect(self, submitted_file: str):
        if self.named_regexp:
            return super().collect(submitted_file)
        p = Path(submitted_file)
        if p.suffix not in self.valid_ext:
            return None
        for nb in self.notebooks:
            copy = r"(?:[ _-]?\(?\d+\)?)?"
            if re.fullmatch(re.escape(nb) + copy, p.stem):
                student = p.parent.name
                if student in ("extracted", "archive") or not student:
                    self.log.warning("cannot tell the student of %s (no student folder)", submitted_file)
                    return None
                return {"student_id": student, "file_id": nb + ".ipynb"}
            m = re.fullmatch(r"(?P<student>[^_\s]+)_(?:.*_)?" + re.escape(nb) + copy, p.stem)
            if m:
                return {"student_id": m.group("student"), "file_id": nb + ".ipynb"}
        return None
