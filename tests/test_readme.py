"""The README's library example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def test_library_example_runs(capsys):
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## As a library") :]
    section = section[: section.index("\n## ", 1)]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for code in blocks:  # every block of the section, in order, as a reader runs them
        exec(compile(code, str(README), "exec"), namespace)  # noqa: S102 - our own README
    assert str(namespace["res"].status) == "converged"
    assert str(namespace["qp"].status) == "converged"
    assert len(namespace["outline"].points) == 360
    assert "converged" in capsys.readouterr().out
    assert namespace["s"].max_step == 0.02
    # The 3-D block: Talos with both soles held, the CoM as far left as it goes.
    res, robot = namespace["res"], namespace["robot"]
    assert str(res.status) == "converged" and res.q.shape == (robot.nq,)
    assert float(np.abs(res.errors[0]).max()) <= 1e-9  # both soles: the first level
