"""Build the lecture decks into offline HTML slides.

Usage (from the repository root)::

    python -m slides.build                       # all decks into slides/_build
    python -m slides.build --out /tmp/slides 01-basic-filter
    python -m slides.build --world synthetic     # results from the kinematic world

Each deck ``slides/decks/NAME.md`` becomes ``OUT/NAME.html``; figures made by
code go to ``OUT/figures/``, copied images to ``OUT/images/``, the style, the
navigation script and the fonts to ``OUT/assets/``. Nothing refers to the
network: open ``OUT/index.html`` or a deck's file in any browser.
"""

from __future__ import annotations

import argparse
import html
import json
import shutil
import sys
import time
from pathlib import Path

import matplotlib

from slides.markup import Deck, DeckError, Image, parse_deck, render_slide

__all__ = ["build", "deck_paths", "SLIDES_DIR", "DECKS_DIR"]

SLIDES_DIR = Path(__file__).resolve().parent
DECKS_DIR = SLIDES_DIR / "decks"
ASSETS_DIR = SLIDES_DIR / "assets"
DEFAULT_OUT = SLIDES_DIR / "_build"
#: Fonts shipped with matplotlib, copied so the slides look the same on every machine.
FONTS = ("DejaVuSans.ttf", "DejaVuSans-Bold.ttf", "DejaVuSans-Oblique.ttf", "DejaVuSans-BoldOblique.ttf", "DejaVuSansMono.ttf", "LICENSE_DEJAVU")


def deck_paths(names: list[str] | None = None) -> list[Path]:
    """The deck sources to build: all of ``slides/decks/*.md``, or those named (stem or path)."""
    if not names:
        paths = sorted(DECKS_DIR.glob("*.md"))
        if not paths:
            raise DeckError(f"no decks in {DECKS_DIR}")
        return paths
    out = []
    for n in names:
        p = Path(n)
        if not p.suffix:
            p = DECKS_DIR / f"{n}.md"
        if not p.is_file():
            known = ", ".join(q.stem for q in sorted(DECKS_DIR.glob("*.md")))
            raise DeckError(f"no deck {n!r} (known: {known})")
        out.append(p)
    return out


def _page(deck: Deck, slides_html: list[str]) -> str:
    title = html.escape(deck.title)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{title}</title>"
        '<link rel="stylesheet" href="assets/slides.css">'
        '<script src="assets/slides.js" defer></script>'
        f'</head><body data-deck="{html.escape(deck.name)}"><div id="stage"><div id="deck">\n'
        + "\n".join(slides_html)
        + '\n</div></div><div id="help" hidden><h2>Keys</h2><table>'
        "<tr><td>&rarr; &darr; Space PageDown Enter</td><td>next slide</td></tr>"
        "<tr><td>&larr; &uarr; Shift+Space PageUp Backspace</td><td>previous slide</td></tr>"
        "<tr><td>Home / End</td><td>first / last slide</td></tr>"
        "<tr><td>digits, then Enter</td><td>go to that slide</td></tr>"
        "<tr><td>N</td><td>speaker notes below the slide</td></tr>"
        "<tr><td>P</td><td>print view: all slides (then Ctrl+P)</td></tr>"
        "<tr><td>F</td><td>full screen</td></tr>"
        "<tr><td>? or H</td><td>this help</td></tr></table></div>"
        "</body></html>\n"
    )


def _index(decks: list[tuple[Deck, str]]) -> str:
    items = "".join(
        f'<li><a href="{html.escape(f)}">{html.escape(d.title)}</a> <span>({len(d.slides)} slides)</span></li>' for d, f in decks
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>FastSLAM course: slides</title>'
        '<link rel="stylesheet" href="assets/slides.css"></head>'
        f'<body class="index"><main><h1>FastSLAM course: slides</h1><ul>{items}</ul>'
        "<p>Open a deck, press <kbd>?</kbd> for the keys, <kbd>P</kbd> and then the browser's print to make a PDF.</p>"
        "</main></body></html>\n"
    )


def build(
    out: str | Path = DEFAULT_OUT,
    decks: list[str] | None = None,
    *,
    world: str = "auto",
    seed: int = 0,
    say=print,
) -> dict:
    """Build ``decks`` (default: all) into the folder ``out``.

    Parameters
    ----------
    out : path
        Output folder; created if needed. Files the build writes are replaced.
    decks : list of str or None
        Deck names (``"01-basic-filter"``) or source paths.
    world : {"auto", "pybullet", "synthetic"}
        Where the result figures' log comes from (see :mod:`slides.figures`).
    seed : int
        Seed of every figure.
    say : callable
        Progress messages.

    Returns
    -------
    dict
        The build manifest, also written to ``OUT/build.json``: decks with
        their files and slide counts, figures with their build times, the
        world used and notes (e.g. a figure that fell back).
    """
    # Figures are plain matplotlib Figures (no pyplot), saved through the Agg canvas:
    # building from a notebook leaves its backend alone.
    from slides.figures import FIGURE_RC, FIGURES, FigureContext

    t0 = time.perf_counter()
    out = Path(out)
    parsed = [parse_deck(p) for p in deck_paths(decks)]
    wanted: dict[str, Image] = {}
    for d in parsed:
        for im in d.images():
            wanted.setdefault(im.target, im)
    unknown = sorted(im.name for im in wanted.values() if im.is_figure and im.name not in FIGURES)
    if unknown:
        raise DeckError(f"unknown figures {', '.join(unknown)}; known: {', '.join(sorted(FIGURES))}")
    missing = sorted(im.target for im in wanted.values() if not im.is_figure and not (SLIDES_DIR / im.target).is_file())
    if missing:
        raise DeckError(f"image files not found under {SLIDES_DIR}: {', '.join(missing)}")

    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "assets" / "fonts").mkdir(parents=True, exist_ok=True)
    for f in ASSETS_DIR.iterdir():
        if f.is_file():
            shutil.copyfile(f, out / "assets" / f.name)
    font_dir = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    for f in FONTS:
        shutil.copyfile(font_dir / f, out / "assets" / "fonts" / f)

    ctx = FigureContext(world=world, seed=seed)
    src: dict[str, str] = {}
    timings: dict[str, float] = {}
    with matplotlib.rc_context(FIGURE_RC):
        for target, im in wanted.items():
            if im.is_figure:
                t = time.perf_counter()
                fig = FIGURES[im.name](ctx)
                rel = f"figures/{im.name}.png"
                fig.savefig(out / rel, metadata={"Software": None})
                fig.clear()
                timings[im.name] = round(time.perf_counter() - t, 3)
                say(f"  figure {im.name:<20} {timings[im.name]:6.2f} s")
            else:
                rel = f"images/{im.target}"
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(SLIDES_DIR / im.target, out / rel)
            src[target] = rel

    built = []
    for d in parsed:
        footer = d.meta.get("short", d.title)
        slides_html = [render_slide(s, src, footer, len(d.slides)) for s in d.slides]
        fname = f"{d.name}.html"
        (out / fname).write_text(_page(d, slides_html), encoding="utf-8")
        built.append((d, fname))
        say(f"  deck {fname}: {len(d.slides)} slides")
    (out / "index.html").write_text(_index(built), encoding="utf-8")
    manifest = {
        "decks": [
            {"name": d.name, "file": f, "title": d.title, "slides": len(d.slides), "titles": [s.title for s in d.slides]}
            for d, f in built
        ],
        "figures": timings,
        "world": ctx.world_used if "log" in ctx._cache else None,
        "log": ctx.source_label() if "log" in ctx._cache else None,
        "notes": ctx.notes,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    (out / "build.json").write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    for n in ctx.notes:
        say(f"  note: {n}")
    say(f"built {len(built)} deck(s) into {out} in {manifest['seconds']:.1f} s (world: {manifest['world']})")
    return manifest


def main(argv: list[str] | None = None) -> int:
    from slides.figures import WORLDS

    ap = argparse.ArgumentParser(prog="python -m slides.build", description=__doc__.split("\n\n")[0])
    ap.add_argument("decks", nargs="*", help="deck names (e.g. 00-introduction) or source files; default: all")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: slides/_build)")
    ap.add_argument("--world", choices=WORLDS, default="auto",
                    help="log of the result figures: PyBullet recording, the synthetic world, or auto (PyBullet if sim.record exists)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every figure (default 0)")
    args = ap.parse_args(argv)
    try:
        build(args.out, args.decks, world=args.world, seed=args.seed)
    except DeckError as e:
        print(f"slides: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
