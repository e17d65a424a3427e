"""A lesson notebook as one self-contained HTML page: math pre-rendered, nothing loaded from the network.

nbconvert's own HTML export loads MathJax (and require.js, fonts) from CDNs,
so without internet its math shows as raw ``$$``. This export typesets every
equation of the markdown cells to inline SVG when the page is built
(:func:`sim.course.mathsvg.latex_to_svg`, the typesetter of the slides and
the feedback pages), takes the cells from nbconvert's ``basic`` template
(which refers to nothing outside the page) and inlines the style sheet.
Images are ``data:`` URIs already; the kit's animations carry their own
player (:func:`sim.animation.player_html`)::

    python -m sim.course.export lesson1_basic_filter.ipynb --out lesson1.html

A notebook is read from ``.ipynb``, or from a jupytext lesson source
(``lessons/lessonN_*.py``, without outputs).
"""

from __future__ import annotations

import argparse
import html
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.cli import CommandError, check_writable_folder, run_guarded, write_atomically
from sim.course.mathsvg import MathError, equation_html, html_page_head

__all__ = ["prerender_math", "notebook_html", "export_html", "add_subcommand", "main"]

#: Display math ``$$...$$`` (over lines), then inline ``$...$`` (one line, not ``\\$``, not empty).
_MATH = re.compile(r"\$\$(.+?)\$\$|(?<![\\$])\$(?!\s)([^$\n]+?)(?<![\s\\])\$(?!\$)", re.S)
#: Code that holds no math: fenced blocks and inline code spans.
_CODE = re.compile(r"^(```|~~~).*?^\1[^\n]*$|(`+)[^`].*?\2", re.S | re.M)

_CSS = """
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: #1b1b1b;
       max-width: 980px; margin: 2em auto; padding: 0 1em; }
.jp-Cell, .cell { margin: 0.6em 0; }
.jp-InputPrompt, .jp-OutputPrompt, .prompt { display: none; }
pre { background: #f6f6f6; padding: 0.6em 0.8em; overflow-x: auto; border-radius: 4px; font-size: 13px; line-height: 1.35; }
.jp-OutputArea pre, .output pre { background: #fff; border-left: 3px solid #ddd; }
img { max-width: 100%; height: auto; }
table { border-collapse: collapse; } td, th { border: 1px solid #ccc; padding: 2px 8px; }
svg.math { display: inline-block; }
.eq { display: block; text-align: center; margin: 0.7em 0; overflow-x: auto; }
code.tex { color: #a00; }
.anchor-link { visibility: hidden; text-decoration: none; } h1:hover .anchor-link, h2:hover .anchor-link,
h3:hover .anchor-link { visibility: visible; }
"""


def prerender_math(markdown: str) -> tuple[str, list[str]]:
    """``markdown`` with every ``$...$`` and ``$$...$$`` replaced by inline SVG (code left alone).

    Returns
    -------
    markdown : str
        Display equations become ``<span class="eq">`` blocks, inline ones a
        bare ``<svg class="math">``; an equation mathtext cannot typeset is
        kept as its TeX in ``<code class="tex">``.
    failed : list of str
        The equations that could not be typeset (their TeX).
    """
    failed: list[str] = []

    def typeset(m: re.Match[str]) -> str:
        display = m.group(1) is not None
        tex = (m.group(1) if display else m.group(2)).strip()
        try:
            return equation_html(tex, display)
        except MathError:
            failed.append(tex)
            return f'<code class="tex">{html.escape(tex)}</code>'

    out, last = [], 0
    for code in _CODE.finditer(markdown):
        out.append(_MATH.sub(typeset, markdown[last:code.start()]))
        out.append(code.group(0))
        last = code.end()
    out.append(_MATH.sub(typeset, markdown[last:]))
    return "".join(out), failed


def read_notebook(path: str | Path) -> Any:
    """A notebook from ``.ipynb`` (nbformat) or a jupytext source (``.py``, ``.md``)."""
    p = Path(path)
    if not p.is_file():
        raise CommandError(f"no notebook at {p}")
    try:
        if p.suffix == ".ipynb":
            import nbformat

            return nbformat.read(p, as_version=4)
        if p.suffix in (".py", ".md"):
            import jupytext

            return jupytext.read(p)
    except Exception as e:  # nbformat and jupytext raise many kinds of errors on a corrupt file
        raise CommandError(f"{p} is not a readable notebook: {type(e).__name__}: {str(e)[:200]}") from None
    raise CommandError(f"{p}: give a notebook (.ipynb) or a jupytext lesson source (.py)")


def notebook_html(nb: Any, title: str) -> tuple[str, list[str]]:
    """The page of a notebook: its cells (nbconvert's ``basic`` template) with math as SVG and inline CSS.

    Returns the page and the equations that could not be typeset.
    """
    import copy

    from nbconvert import HTMLExporter
    from pygments.formatters import HtmlFormatter

    nb = copy.deepcopy(nb)
    failed: list[str] = []
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            cell.source, bad = prerender_math(cell.source)
            failed += bad
    body, _ = HTMLExporter(template_name="basic").from_notebook_node(nb)
    css = _CSS + HtmlFormatter().get_style_defs(".highlight")
    page = f"{html_page_head(title, css)}\n<body>\n{body}\n</body></html>\n"
    return page, failed


def export_html(notebook: str | Path, out: str | Path, *, force: bool = False) -> tuple[Path, list[str]]:
    """Write the offline page of ``notebook`` to ``out`` (``.html`` appended if missing).

    An existing ``out`` is replaced only with ``force``, and only if it is an
    HTML page. Returns the path and the equations that could not be typeset.

    Raises
    ------
    CommandError
        The notebook cannot be read, or ``out`` cannot be written.
    """
    path = Path(out)
    if path.suffix.lower() not in (".html", ".htm"):
        path = path.with_name(path.name + ".html")
    if path.is_dir():
        raise CommandError(f"--out {path} is a folder; give a file name")
    if path.exists():
        if not force:
            raise CommandError(f"{path} exists; pass --force to replace it")
        with open(path, "rb") as f:
            head = f.read(64).lstrip().lower()
        if head and not head.startswith((b"<!doctype html", b"<html")):
            raise CommandError(f"{path} exists and is not an HTML page; not replacing it, even with --force")
    check_writable_folder(path.parent)
    nb = read_notebook(notebook)
    page, failed = notebook_html(nb, Path(notebook).stem)
    write_atomically(path, lambda tmp: tmp.write_text(page, encoding="utf-8"), force=force)
    return path, failed


_DESCRIPTION = ("Export a notebook (.ipynb, or a jupytext lesson source .py) as one self-contained HTML page: "
                "equations typeset to inline SVG, styles inline, images and animations embedded; the page loads "
                "nothing from the network.")


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("notebook", metavar="NOTEBOOK", help="the notebook (.ipynb) or lesson source (.py)")
    p.add_argument("--out", required=True, metavar="FILE", help="output page (.html is appended if missing)")
    p.add_argument("--force", action="store_true", help="replace FILE if it exists (only an HTML page)")
    p.set_defaults(func=lambda args: run_guarded(p.prog, lambda: _run(args)))


def add_subcommand(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]", name: str = "export-html") -> None:
    """Add the export as a subcommand (it sets ``func``: ``args.func(args)`` returns the exit status)."""
    _configure(subparsers.add_parser(name, help="export a lesson notebook as one HTML page that works offline",
                                     description=_DESCRIPTION))


def _run(args: argparse.Namespace) -> int:
    if not args.out.strip():
        raise CommandError("--out is empty; give a file name")
    path, failed = export_html(args.notebook, args.out, force=args.force)
    for tex in failed:
        print(f"warning: could not typeset ${tex[:80]}$ (shown as TeX)", file=sys.stderr)
    print(f"wrote {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim.course.export NOTEBOOK --out FILE [--force]``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m sim.course.export", description=_DESCRIPTION)
    _configure(parser)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
