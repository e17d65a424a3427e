"""What every slide figure shares: the registry, the context, sizes and style.

Each figure is a function ``fig_name(ctx) -> Figure`` registered with
:func:`figure` in :data:`FIGURES` under the name a deck uses
(``![caption](fig:name)``). The functions are deterministic: every random draw
comes from a generator seeded from ``ctx.seed`` and the figure's name
(:meth:`FigureContext.rng`), and every run of the filter from
:meth:`FigureContext.run`. Figures are plain :class:`matplotlib.figure.Figure`
objects (no pyplot, no global state); the builder saves and closes them.

The world the results come from is chosen by one switch,
:attr:`FigureContext.world`: ``"pybullet"`` records the kit's loop scenario
with :func:`sim.record.record`, ``"synthetic"`` uses :func:`sim.synthetic.simulate`,
and ``"auto"`` (the default) takes PyBullet when :mod:`sim.record` exists.

The figures themselves live in one module per session (:mod:`slides.figures_intro`,
:mod:`slides.figures_tree`, ...); :mod:`slides.figures` imports them all.
"""

from __future__ import annotations

import importlib.util
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sim.log import Log
from solutions.fastslam import FastSLAMConfig, FastSLAMResult, run_fastslam

__all__ = ["FigureContext", "FIGURES", "FIGURE_RC", "WORLDS", "FULL", "HALF", "figure"]

WORLDS = ("auto", "pybullet", "synthetic")

#: Matplotlib settings for every slide figure: DejaVu Sans like the slide text,
#: sizes readable from the back of a lecture room.
FIGURE_RC: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 13,
    "axes.titlesize": 14,
    "axes.labelsize": 13,
    "legend.fontsize": 11,
    "xtick.labelsize": 11,
    "ytick.labelsize": 11,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.25,
    "mathtext.fontset": "cm",
    "savefig.dpi": 200,
}


@dataclass
class FigureContext:
    """What the figures share: the world switch, the seed, and the cached log and runs.

    Attributes
    ----------
    world : {"auto", "pybullet", "synthetic"}
        Where the log of the result figures comes from (see the module docstring).
    seed : int
        Seed of the recording, the filter runs and the illustrations.
    scenario : str
        The PyBullet scenario to record.
    n_particles : int
        ``M`` of the result run.
    notes : list of str
        What the build should tell its user (e.g. a renderer that is missing).
    """

    world: str = "auto"
    seed: int = 0
    scenario: str = "loop"
    n_particles: int = 100
    notes: list[str] = field(default_factory=list)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.world not in WORLDS:
            raise ValueError(f"world must be one of {', '.join(WORLDS)}, got {self.world!r}")

    @property
    def world_used(self) -> str:
        """``"pybullet"`` or ``"synthetic"``: the world that ``"auto"`` resolves to."""
        if self.world != "auto":
            return self.world
        return "pybullet" if importlib.util.find_spec("sim.record") is not None else "synthetic"

    def rng(self, name: str) -> np.random.Generator:
        """A generator for the figure ``name``, independent of the build order."""
        return np.random.default_rng([self.seed, zlib.crc32(name.encode())])

    def log(self) -> Log:
        """The run every result figure shows (recorded once per build)."""
        if "log" not in self._cache:
            if self.world_used == "pybullet":
                from sim.record import record
                from sim.scenario import load_scenario

                self._cache["log"] = record(load_scenario(self.scenario), seed=self.seed)
            else:
                from sim.synthetic import simulate

                self._cache["log"] = simulate(rng=self.seed)
        return self._cache["log"]

    def run(self) -> FastSLAMResult:
        """FastSLAM 1.0 with ``n_particles`` on :meth:`log` (run once per build)."""
        if "run" not in self._cache:
            self._cache["run"] = run_fastslam(self.log(), FastSLAMConfig(n_particles=self.n_particles), self.seed)
        return self._cache["run"]

    def source_label(self) -> str:
        log = self.log()
        return f"{log.source}, {log.n_steps} steps, {len(log.landmark_id)} landmarks"


#: Figure sizes [in] that fill a slide's content area (1152 x ~520 CSS px) or one of two
#: columns at about 100 CSS px per inch, so that 13 pt text shows at about 18 px.
FULL = (11.5, 5.0)
HALF = (5.6, 5.0)

FIGURES: dict[str, Callable[[FigureContext], Figure]] = {}


def figure(name: str) -> Callable[[Callable[[FigureContext], Figure]], Callable[[FigureContext], Figure]]:
    """Register a figure function under ``name``."""

    def deco(fn: Callable[[FigureContext], Figure]) -> Callable[[FigureContext], Figure]:
        if name in FIGURES:
            raise ValueError(f"figure {name!r} registered twice")
        FIGURES[name] = fn
        return fn

    return deco


def _fig(w: float, h: float, nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Figure, Any]:
    fig = Figure(figsize=(w, h), layout="constrained")
    ax = fig.subplots(nrows, ncols, **kw)
    return fig, ax


def _zoom(ax: Any, pts: np.ndarray, margin: float = 0.15) -> None:
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = margin * max(float((hi - lo).max()), 1e-3)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
