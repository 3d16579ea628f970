"""The cloud of postures the reference starts from.

For ``n <= 4`` a full grid over the joint box (faces, edges and corners included).
Otherwise: every limit corner where ``2^n <= 2^14`` (random corners beyond), sign
patterns over ``{Min, 0, Max}`` with at most three switches (two beyond 24 joints),
prefixes at a limit with a straight or curled tail, uniform samples and samples
concentrated near the limits (``Beta(¼, ¼)``). Unlimited joints are sampled over
``[-π, π]``.
"""

from __future__ import annotations

from itertools import combinations, product

import numpy as np

from qpcom.region.problem import RegionProblem

__all__ = ["run_patterns", "posture_cloud"]


def run_patterns(n: int, max_switches: int, values: int) -> np.ndarray:
    """Patterns (k, n) of level indices ``0 .. values-1`` made of at most ``max_switches + 1`` runs.

    Adjacent runs have different levels, so every pattern appears once.
    """
    out = []
    for s in range(min(max_switches, n - 1) + 1):
        for cuts in combinations(range(1, n), s):
            bounds = (0, *cuts, n)
            for labels in product(range(values), repeat=s + 1):
                if any(labels[i] == labels[i + 1] for i in range(s)):
                    continue
                row = np.empty(n, dtype=np.int8)
                for r in range(s + 1):
                    row[bounds[r] : bounds[r + 1]] = labels[r]
                out.append(row)
    return np.array(out, dtype=np.int8)


def posture_cloud(problem: RegionProblem, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Candidate postures (N, n) of ``problem`` (see the module docstring).

    Parameters
    ----------
    problem : RegionProblem
    samples : size of each random part (the grid has about this many for ``n <= 4``).
    rng : seeded generator of the random parts.
    """
    n, lo, hi = problem.n, problem.slo, problem.shi
    parts = []
    if n <= 4:
        m = max(3, int(round(samples ** (1.0 / n))))
        axes = [np.linspace(lo[i], hi[i], m) for i in range(n)]
        parts.append(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n))
        return np.concatenate(parts)
    if n <= 14:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)) & 1
        parts.append(np.where(bits == 1, hi, lo))
    else:
        c = rng.integers(0, 2, (samples // 4, n))
        parts.append(np.where(c == 1, hi, lo))
    mid = np.clip(0.0, lo, hi)
    levels = np.stack((lo, mid, hi))  # (3, n)
    pat = run_patterns(n, 3 if n <= 24 else 2, 3)
    parts.append(levels[pat, np.arange(n)])
    # prefix at a limit, tail at a constant value (curled or straight tail)
    fr = np.linspace(0.0, 1.0, 9)
    rows = []
    for k in range(n + 1):
        for lim in (lo, hi):
            for f in fr:
                r = lo + f * (hi - lo)
                r[:k] = lim[:k]
                rows.append(r)
    parts.append(np.array(rows))
    parts.append(rng.uniform(lo, hi, (samples, n)))
    b = rng.beta(0.25, 0.25, (samples, n))
    parts.append(lo + b * (hi - lo))
    return np.concatenate(parts)
