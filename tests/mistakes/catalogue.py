"""The lessons' catalogues: every module ``tests/mistakes/lessonN.py``, by lesson."""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

CATALOGUES = {
    info.name: importlib.import_module(f"mistakes.{info.name}")
    for info in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda i: i.name)
    if info.name.startswith("lesson")
}
