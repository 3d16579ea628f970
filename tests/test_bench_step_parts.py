"""comparisons/bench_step_parts.py: a short run on Talos writes its table."""

from __future__ import annotations

import pytest
from conftest import run_comparison

pytest.importorskip("pinocchio")


def test_bench_step_parts_writes_its_table(tmp_path):
    out = tmp_path / "parts.md"
    proc = run_comparison(
        "bench_step_parts.py", "--steps", "20", "--repeat", "2", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    text = out.read_text(encoding="utf-8")
    assert "| prioritized QP step (DAQP, warm) |" in text and "| cic-active step |" in text
    levels = [line for line in text.splitlines() if line.startswith("| ") and "%" in line]
    assert len(levels) == 3  # two soles, then the CoM
    assert "release tests per step" in text
