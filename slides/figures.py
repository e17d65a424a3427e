"""The slides' figures, made by the reference code at build time.

:mod:`slides.figkit` holds what the figures share (the registry :data:`FIGURES`,
:class:`FigureContext`, sizes and style); each session's figures register
themselves there when their module is imported, which this module does, in
deck order.
"""

from __future__ import annotations

# Importing a session's module registers its figures, in deck order.
from slides import figures_intro  # noqa: F401
from slides import figures_tree  # noqa: F401
from slides import figures_association  # noqa: F401
from slides import figures_detection  # noqa: F401
from slides.figkit import FIGURE_RC, FIGURES, FULL, HALF, WORLDS, FigureContext, figure

__all__ = ["FigureContext", "FIGURES", "FIGURE_RC", "WORLDS", "FULL", "HALF", "figure"]
