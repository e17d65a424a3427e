"""The mistake catalogue as a table in ``autograder/README.md``.

``python tests/mistakes/table.py`` rewrites the part of the README between
the two markers; ``tests/test_mistakes.py`` checks that it is current. The
table shows what the catalogue declares (the tests check each declaration)
and the lines a student writes per lesson
(:func:`autograder.notebooks.student_lines`).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BEGIN = "<!-- mistake catalogue: made by tests/mistakes/table.py -->"
END = "<!-- end of the mistake catalogue -->"
README = Path(__file__).resolve().parents[2] / "autograder" / "README.md"


def _points(harness) -> dict[str, float]:
    return {c.metadata["nbgrader"]["grade_id"]: c.metadata["nbgrader"].get("points", 0)
            for c in harness.notebook.cells if c.metadata.get("nbgrader", {}).get("grade")}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def section() -> str:
    """The README's catalogue section, markers included."""
    from autograder.notebooks import student_lines
    from mistakes.catalogue import CATALOGUES

    out = [BEGIN, ""]
    for lesson, module in CATALOGUES.items():
        harness = module.HARNESS
        points = _points(harness)
        total = sum(points[c] for ids in harness.tasks.values() for c in ids)
        caught = sum(m.says is not None for m in module.MISTAKES.values())
        lines = student_lines(harness.notebook)
        out += [f"#### {lesson}: {len(module.MISTAKES)} mistakes, {caught} caught by a public self-check; "
                f"{len(module.ALTERNATIVES)} correct alternatives score {total:g}/{total:g}", "",
                f"The student writes {len(lines)} functions, {sum(lines.values())} lines: "
                + ", ".join(f"`{name}` {n}" for name, n in lines.items()) + ".", "",
                "| mistake | task | public self-check | points lost (hidden test cells) |",
                "|---|---|---|---|"]
        for name, m in sorted(module.MISTAKES.items(), key=lambda kv: (harness.task_of(kv[1].loses), kv[0])):
            seen = f"fails, message matches `{m.says}`" if m.says is not None else f"passes: {m.hidden_only}"
            lost = sum(points[c] for c in m.loses)
            out.append(f"| {_cell(m.what)} (`{name}`) | `{harness.task_of(m.loses)}` | {_cell(seen)} | "
                       f"{lost:g} ({', '.join(f'`{c}`' for c in sorted(m.loses))}) |")
        if module.ALTERNATIVES:
            out += ["", "Correct alternatives (full marks, every self-check passes): "
                    + "; ".join(f"{_cell(a.what)} (`{n}`)" for n, a in sorted(module.ALTERNATIVES.items())) + "."]
        out.append("")
    out.append(END)
    return "\n".join(out)


def write(readme: Path = README) -> None:
    text = readme.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{readme}: the markers {BEGIN!r} and {END!r} are missing")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(head + section() + tail, encoding="utf-8")


if __name__ == "__main__":
    write()
    print(f"wrote the mistake catalogue into {README}")
