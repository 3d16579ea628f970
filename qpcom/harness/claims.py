"""The paper's claims (SPEC section 6) against what a comparison measured.

Each claim is a dict with ``paper`` (the quoted claim), ``measured`` (rows of numbers
taken from the records) and ``how`` (what the numbers are).
"""

from __future__ import annotations

import math

import numpy as np

from qpcom.harness.records import Comparison, passes_hist
from qpcom.region.metrics import REACH_RTOL

__all__ = ["claims", "CIC_METHODS"]

CIC_METHODS = ("cic", "cic-clamp", "cic-active")
"""The methods with CIC inner passes (the first claim)."""


def _cic_passes(cmp: Comparison) -> dict:
    by: dict[str, list[np.ndarray]] = {}
    for r in cmp.points:
        if r.finish == "raw" and r.method in CIC_METHODS:
            by.setdefault(r.method, []).append(r.passes)
    rows = []
    for m, arrs in by.items():
        p = np.concatenate(arrs)
        at = p[p >= 2]
        rows.append(
            {
                "method": m,
                "steps": int(p.size),
                "steps_at_limits": int(at.size),
                "one_resolve_share": float((at == 2).mean()) if at.size else math.nan,
                "passes_hist": passes_hist(p),
                "passes_max": int(p.max()) if p.size else 0,
            }
        )
    return {
        "paper": "CIC provides the solution generally in one iteration per simulation step "
        "when joints reach limits",
        "measured": rows,
        "how": "raw runs (finish=None) over every border point; a step 'at limits' is one "
        "whose first pass flagged a joint (passes >= 2); one_resolve_share is the share of "
        "those steps that needed exactly one re-solve (passes == 2)",
    }


def _fig2_paths(cmp: Comparison) -> dict:
    rows = [
        {
            "scenario": r.scenario,
            "method": r.method,
            "backend": r.backend,
            "goal_index": r.goal_index,
            "steps": r.steps,
            "steps_to_reach": r.steps_to_reach,
            "path_ratio": r.path_ratio,
            "error": r.error,
            "status": r.status,
        }
        for r in cmp.paths
        if r.finish == "raw"
    ]
    return {
        "paper": "each goal is achieved in a few iterations, along a nearly straight trajectory",
        "measured": rows,
        "how": f"raw runs; steps_to_reach: steps until |G - g| <= {REACH_RTOL:g} x reach; "
        "path_ratio: CoM path length over the straight distance between start and end",
    }


def _arm20_speed(cmp: Comparison) -> dict:
    rows = []
    for o in cmp.outlines:
        if o.scenario != "arm20":
            continue
        sps = 1.0 / o.step_seconds_median if o.step_seconds_median > 0 else math.nan
        rows.append(
            {
                "method": o.method,
                "backend": o.backend,
                "finish": o.finish,
                "protocol": o.protocol,
                "points": o.points,
                "outline_seconds": o.outline_seconds,
                "points_per_second": o.points_per_second,
                "steps_per_second": sps,
            }
        )
    return {
        "paper": "20-dof reachable-space outline at interactive rates, 10 images/s (SGI Indigo "
        "II, 100 MHz R4000)",
        "measured": rows,
        "how": "one image of the paper is one simulation step, so steps_per_second (1 / median "
        "step time) compares with the paper's 10 images/s; points_per_second = border points "
        "/ summed solve time of the outline",
    }


def claims(cmp: Comparison) -> dict:
    """``cic_passes``, ``fig2_paths`` and ``arm20_speed``: the paper's claims, measured."""
    return {
        "cic_passes": _cic_passes(cmp),
        "fig2_paths": _fig2_paths(cmp),
        "arm20_speed": _arm20_speed(cmp),
    }
