"""comparisons/bench_robots.py: a tiny run (bolt, point feet held by position)."""

from __future__ import annotations

import pytest
from conftest import run_comparison

pytest.importorskip("pinocchio")


def test_bench_robots_writes_its_table(tmp_path):
    out = tmp_path / "robots.md"
    proc = run_comparison("bench_robots.py", "--robots", "bolt", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    text = out.read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("| bolt | position")]
    if not rows:
        pytest.skip("example-robot-data without bolt")
    assert len(rows) == 6 and all("| converged |" in r for r in rows)
    assert "| bolt | " in text.split("16-goal outline")[1]
