"""benchmarks/results.py keeps one section per benchmark in RESULTS.md."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.fast

_spec = importlib.util.spec_from_file_location("bench_results", Path(__file__).parents[1] / "benchmarks" / "results.py")
results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results)


def test_a_section_is_replaced_and_the_others_are_kept(tmp_path):
    f = tmp_path / "RESULTS.md"
    results.record("tree", "Tree", "| a |\n|---|\n| 1 |", argv=["benchmarks/bench_tree.py", "--n", "5"], path=f)
    results.record("detection", "Detection", "recall 0.9", argv=["bench_detection.py"], path=f)
    results.record("tree", "Tree", "| a |\n|---|\n| 2 |", argv=["benchmarks/bench_tree.py"], path=f)
    text = f.read_text()
    assert text.startswith("# Measured results")
    assert text.count("<!-- begin tree -->") == 1 and "| 2 |" in text and "| 1 |" not in text
    assert "recall 0.9" in text and text.index("begin tree") < text.index("begin detection")
    assert "`python benchmarks/bench_tree.py`" in text and " cores, Python " in text


def test_a_bad_key_is_refused(tmp_path):
    with pytest.raises(ValueError, match="section key"):
        results.record("Tree Map", "x", "y", argv=["x"], path=tmp_path / "R.md")
