"""Figures of standing spatial figures: the CoM ground region and border postures in 3-D.

A standing scenario (SPEC section 8) holds its soles first and moves the ground projection
of the CoM second. This module draws, without pyplot (a
:class:`matplotlib.figure.Figure` on an Agg canvas):

============================  ============================================================
function                      figure
============================  ============================================================
:func:`ground_region_figure`  the CoM ground region: traced border points coloured by the
                              joint limits that bind there, the outline through them (and
                              a reference outline), the start CoM, the soles and their
                              support polygon
:func:`posture_figure`        border postures in 3-D in the paper's style: segments
                              between joint origins, joints on a limit in red, the CoM
                              with its ground projection, the soles
:func:`standing_figures`      both, traced and saved as PNG for a named scenario
============================  ============================================================

Binding limits
--------------
At a border configuration ``q`` (chart coordinates) for the ground goal ``g``, the CoM
level's gradient on the manifold of the held frames is

    γ = −J_cᵀ (g − c(q)) + J_hᵀ μ,

``J_c`` (2, nv) the CoM ground Jacobian, ``J_h`` the held rows and ``μ`` their multipliers
(:func:`qpcom.optimality.held_multipliers`). The multiplier of a joint on its lower limit
is ``λ_j = γ_j``, on its upper limit ``λ_j = −γ_j`` [m²/rad]; it is positive where the
limit holds the CoM back. A limit *binds* at a point when ``λ_j >= BINDING_ATOL`` and
``λ_j >= BINDING_FRACTION · max λ``: the group of a point is the set of its binding limits,
and points with the same group share a colour and a legend entry.

Soles
-----
The sole of a held frame is the ground footprint (convex hull of the projected corners)
of the collision box of the link that carries it, read from a URDF that has such boxes
(Talos: ``talos_reduced_box.urdf`` of ``example-robot-data``, 0.21 × 0.13 m boxes under
the ankles), or a :class:`FootSize` rectangle along the frame's forward axis (the human
model has no collision geometry). The support polygon is the convex hull of the soles.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # type: ignore[import-untyped]

from qpcom.errors import InvalidInputError
from qpcom.optimality import LIMIT_ATOL, held_multipliers, limit_masks
from qpcom.region.spatial import convex_hull, polygon_area, trace_ground
from qpcom.robot import RobotModel, load_pinocchio
from qpcom.scenarios import Scenario, robot_data_dir
from qpcom.tasks import FrameTask, TaskGroup
from qpcom.validation import check_int, check_positive
from qpcom.viz.drawing import LIMIT_COLOR

__all__ = [
    "BINDING_ATOL",
    "BINDING_FRACTION",
    "FootSize",
    "HUMAN_FOOT",
    "SOLE_BOX_URDFS",
    "collision_boxes",
    "binding_limits",
    "binding_group",
    "group_label",
    "joint_label",
    "held_frames",
    "sole_polygons",
    "support_polygon",
    "ground_region_figure",
    "posture_figure",
    "standing_figures",
]

BINDING_ATOL = 1e-9
"""Smallest multiplier ``λ_j`` [m²/rad] of a limit that binds (below: stationary noise)."""
BINDING_FRACTION = 0.5
"""A limit binds at a point when its multiplier is at least this fraction of the largest
there: the limits that hold the CoM back most, not every joint that touched a stop."""

SOLE_BOX_URDFS: dict[str, tuple[str, ...]] = {
    "talos-standing": ("talos_data", "robots", "talos_reduced_box.urdf"),
}
"""URDF with collision boxes under the feet, per scenario, relative to
:func:`qpcom.scenarios.robot_data_dir` (its kinematics may differ; only the boxes are
read, placed on the scenario's own links)."""


@dataclass(frozen=True)
class FootSize:
    """A sole rectangle in a held frame: ``back``/``front`` along its forward axis [m].

    The forward axis is the frame's x axis projected on the ground, the lateral one
    horizontal and orthogonal to it; the rectangle spans ``[-back, front] × [-half_width,
    half_width]`` around the frame's ground projection.
    """

    back: float
    front: float
    half_width: float

    def __post_init__(self) -> None:
        """Check the sizes: finite, a positive length ``back + front`` and half-width."""
        for name in ("back", "front", "half_width"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InvalidInputError(f"{name}: expected a finite length [m], got {v!r}")
        if not self.back + self.front > 0:
            raise InvalidInputError(
                f"back + front: expected a positive foot length, got {self.back + self.front}"
            )
        check_positive("half_width", self.half_width)


HUMAN_FOOT = FootSize(back=0.06, front=0.20, half_width=0.05)
"""An adult foot (0.26 × 0.10 m, the ankle 0.06 m ahead of the heel) for ``human-standing``."""

SOLE_FEET: dict[str, FootSize] = {"human-standing": HUMAN_FOOT}
"""Sole rectangles of the scenarios without collision boxes."""

TALOS_JOINTS: dict[str, str] = {
    "leg_{s}_1_joint": "{S} hip yaw",
    "leg_{s}_2_joint": "{S} hip roll",
    "leg_{s}_3_joint": "{S} hip pitch",
    "leg_{s}_4_joint": "{S} knee",
    "leg_{s}_5_joint": "{S} ankle pitch",
    "leg_{s}_6_joint": "{S} ankle roll",
    "arm_{s}_1_joint": "{S} shoulder yaw",
    "arm_{s}_2_joint": "{S} shoulder roll",
    "arm_{s}_3_joint": "{S} upper-arm yaw",
    "arm_{s}_4_joint": "{S} elbow",
    "arm_{s}_5_joint": "{S} forearm yaw",
    "arm_{s}_6_joint": "{S} wrist roll",
    "arm_{s}_7_joint": "{S} wrist pitch",
    "gripper_{s}_joint": "{S} gripper",
}
"""Talos's URDF joint names (PAL Robotics' numbering, ``{s}`` a side) by their axes in
``half_sitting``: z yaw, x roll, y pitch."""
HUMAN_AXES: dict[str, str] = {"Z": "pitch", "X": "roll", "Y": "yaw"}
"""The axis letters of ``human.urdf``'s joint names (``<side>_<part>_<axis>``): the URDF is
y-up, x forward, so once ``human-standing`` turns it z-up its z axis is lateral (pitch),
x forward (roll) and y vertical (yaw)."""
_HUMAN_NAME = re.compile(r"^(left|right|middle)_(\w+)_([XYZ])$")
_GLOSS = {
    pattern.format(s=side): gloss.format(S=side[0].upper())
    for pattern, gloss in TALOS_JOINTS.items()
    for side in ("left", "right")
} | {
    "torso_1_joint": "torso yaw",
    "torso_2_joint": "torso pitch",
    "head_1_joint": "head pitch",
    "head_2_joint": "head yaw",
}

_GROUP_COLORS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#7f7f7f",
)
_SUPPORT_COLOR = "#e8c9a0"
_SOLE_EDGE = "#8a5a2b"
_REGION_FILL = "#dfe8f3"
_DPI = 110
_POINT_STYLE: dict[str, Any] = {"ls": "none", "marker": "o", "ms": 6.5, "mec": "k", "mew": 0.5}
_RING_STYLE: dict[str, Any] = {
    "ls": "none",
    "marker": "o",
    "ms": 11,
    "mfc": "none",
    "mec": LIMIT_COLOR,
    "mew": 1.4,
}
MAX_POSTURES = 6
"""Most postures :func:`posture_figure` draws (one 3-D panel each)."""
VIEW_ELEVATION = 16.0
"""Elevation of the camera of the 3-D panels [deg]."""
VIEW_OBLIQUE = 25.0
"""The camera looks across the lean (from its right-hand side) turned by this [deg]."""


class GroundPointLike(Protocol):
    """A traced point: its ground goal (2,), final configuration (nq,) and solver status."""

    goal: Any
    configuration: Any
    status: str


# --------------------------------------------------------------------------- inputs
def _robot(scenario: Scenario) -> RobotModel:
    """Return the scenario's spatial model, or raise naming what came."""
    if not isinstance(scenario, Scenario):
        raise InvalidInputError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    model = scenario.model
    if not isinstance(model, RobotModel):
        raise InvalidInputError(
            f"scenario: expected a standing spatial scenario (a RobotModel, e.g. "
            f"'talos-standing'), got {scenario.name!r} with a {type(model).__name__}"
        )
    return model


def held_frames(scenario: Scenario) -> list[str]:
    """Names of the frames the scenario holds (its :class:`FrameTask` s above the CoM level)."""
    k = scenario.com_level
    if k < 0:
        raise InvalidInputError(f"scenario: expected a CoM task in {scenario.name!r}, got none")
    members = [
        m for t in scenario.tasks[:k] for m in (t.tasks if isinstance(t, TaskGroup) else (t,))
    ]
    return [t.frame for t in members if isinstance(t, FrameTask)]


# --------------------------------------------------------------------------- binding limits
def binding_limits(
    scenario: Scenario, goal: Any, configuration: Any
) -> list[tuple[str, str, float]]:
    """Limits that hold the CoM back at a configuration, largest multiplier first.

    Parameters
    ----------
    scenario : a standing scenario (its stack with the CoM goal moved to ``goal``).
    goal : (2,) ground goal [m].
    configuration : (nq,) configuration (or (nv,) chart coordinates).

    Returns
    -------
    ``[(joint name, "Min" | "Max", λ [m²/rad]), ...]`` for every chart coordinate on a
    limit with ``λ >= BINDING_ATOL`` (see the module docstring), sorted by ``λ``.
    """
    model = _robot(scenario)
    tasks = scenario.with_com_goal(goal)
    x = model.check_posture(configuration, "configuration")
    fr = model.frames(x)
    k = scenario.com_level
    evals = [t.evaluate(model, fr) for t in tasks[: k + 1]]
    e, J = evals[-1]
    g = -(J.T @ e)
    at_lo, at_hi = limit_masks(x, model.lower, model.upper, LIMIT_ATOL)
    free = ~(at_lo | at_hi)
    if k > 0:
        Jh = np.vstack([Jl for _, Jl in evals[:-1]])
        g = g + Jh.T @ held_multipliers(Jh, g, free, at_lo, at_hi)
    lam = np.where(at_lo, g, np.where(at_hi, -g, 0.0))
    out = [
        (model.names[i], "Min" if at_lo[i] else "Max", float(lam[i]))
        for i in np.flatnonzero(lam >= BINDING_ATOL)
    ]
    return sorted(out, key=lambda b: -b[2])


def binding_group(
    bindings: Sequence[tuple[str, str, float]], fraction: float = BINDING_FRACTION
) -> tuple[tuple[str, str], ...]:
    """Return the group of a point: its limits with ``λ >= fraction · max λ``, sorted by name."""
    if not bindings:
        return ()
    top = max(b[2] for b in bindings)
    return tuple(sorted((n, s) for n, s, lam in bindings if lam >= fraction * top))


def joint_label(name: str, scenario: str | None = None) -> str:
    """Readable name of a URDF joint of a scenario.

    Talos's joints by :data:`TALOS_JOINTS`; ``human-standing``'s by :data:`HUMAN_AXES`
    (``"left_ankle_Z"`` → ``"L ankle pitch"``); any other name tidied
    (``"elbow_joint"`` → ``"elbow"``, underscores as spaces).
    """
    gloss = _GLOSS.get(name)
    if gloss is not None:
        return gloss
    if scenario == "human-standing":
        m = _HUMAN_NAME.match(name)
        if m is not None:
            side, part, axis = m.groups()
            who = {"left": "L ", "right": "R ", "middle": ""}[side]
            return f"{who}{part.replace('_joint', '').replace('_', ' ')} {HUMAN_AXES[axis]}"
    tidy = name[: -len("_joint")] if name.endswith("_joint") else name
    return tidy.replace("_", " ")


def group_label(group: Sequence[tuple[str, str]], scenario: str | None = None) -> str:
    """Legend text of a group: ``"L ankle roll max + R ankle roll max"``; none: ``"no limit binds"``."""
    if not group:
        return "no limit binds"
    return " + ".join(f"{joint_label(n, scenario)} {s.lower()}" for n, s in group)


# --------------------------------------------------------------------------- soles
def _floats(text: str | None, default: str) -> list[float]:
    return [float(v) for v in (text or default).split()]


def collision_boxes(urdf: str | Path) -> dict[str, list[np.ndarray]]:
    """Collision boxes of a URDF: per link, the (8, 3) corners in the link's frame [m].

    Raises
    ------
    InvalidInputError
        The file cannot be read or parsed as XML.
    """
    try:
        root = ET.parse(str(urdf)).getroot()
    except (OSError, ET.ParseError) as e:
        raise InvalidInputError(f"urdf: could not read {str(urdf)!r}: {e}") from e
    rpy_matrix = load_pinocchio().rpy.rpyToMatrix
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    out: dict[str, list[np.ndarray]] = {}
    for link in root.iter("link"):
        for col in link.iter("collision"):
            box = col.find("geometry/box")
            if box is None:
                continue
            size = np.array(_floats(box.get("size"), "0 0 0"))
            origin = col.find("origin")
            xyz = np.array(_floats(None if origin is None else origin.get("xyz"), "0 0 0"))
            rpy = _floats(None if origin is None else origin.get("rpy"), "0 0 0")
            R = np.asarray(rpy_matrix(*rpy), dtype=float)  # URDF's Rz(yaw) Ry(pitch) Rx(roll)
            corners = xyz + (0.5 * signs * size) @ R.T
            out.setdefault(str(link.get("name")), []).append(corners)
    return out


def _frame_pose(model: RobotModel, x: np.ndarray, fid: int) -> np.ndarray:
    return np.asarray(model.frames(x).placement(fid).homogeneous, dtype=float)


def _box_sole(model: RobotModel, x: np.ndarray, frame: str, boxes: dict) -> np.ndarray:
    """Footprint of the collision boxes of the first link carrying ``frame`` that has one."""
    fid = model.frame_id(frame)
    while fid > 0:
        f = model.model.frames[fid]
        if f.name in boxes:
            M = _frame_pose(model, x, fid)
            pts = np.vstack([c @ M[:3, :3].T + M[:3, 3] for c in boxes[f.name]])
            return convex_hull(pts[:, :2])
        fid = int(f.parentFrame)
    raise InvalidInputError(
        f"urdf: no collision box on the links that carry frame {frame!r}; pass foot=FootSize(...)"
    )


def _rect_sole(model: RobotModel, x: np.ndarray, frame: str, foot: FootSize) -> np.ndarray:
    """Return the :class:`FootSize` rectangle (4, 2) of ``frame`` on the ground, counter-clockwise."""
    M = _frame_pose(model, x, model.frame_id(frame))
    fwd = M[:2, 0]
    if np.linalg.norm(fwd) < 1e-6:
        raise InvalidInputError(f"foot: frame {frame!r} has its x axis vertical (no forward axis)")
    fwd = fwd / np.linalg.norm(fwd)
    lat = np.array([-fwd[1], fwd[0]])
    p = M[:2, 3]
    a, b, w = foot.back, foot.front, foot.half_width
    return np.array(
        [p - a * fwd - w * lat, p + b * fwd - w * lat, p + b * fwd + w * lat, p - a * fwd + w * lat]
    )


def sole_polygons(
    scenario: Scenario,
    configuration: Any = None,
    *,
    urdf: str | Path | None = None,
    foot: FootSize | None = None,
) -> dict[str, np.ndarray]:
    """Ground footprint (k, 2) [m] of each held frame's sole, counter-clockwise.

    Parameters
    ----------
    scenario : a standing scenario.
    configuration : (nq,) where the soles are (default the start ``scenario.q0``).
    urdf : a URDF with collision boxes on the foot links (default
        :data:`SOLE_BOX_URDFS` for the scenario's name).
    foot : a :class:`FootSize` rectangle instead (default :data:`SOLE_FEET`).

    Raises
    ------
    InvalidInputError
        No URDF with boxes and no foot size is known for the scenario.
    """
    model = _robot(scenario)
    x = model.check_posture(
        scenario.q0 if configuration is None else configuration, "configuration"
    )
    frames = held_frames(scenario)
    if urdf is None and foot is None:
        if scenario.name in SOLE_BOX_URDFS:
            urdf = robot_data_dir().joinpath(*SOLE_BOX_URDFS[scenario.name])
        else:
            foot = SOLE_FEET.get(scenario.name)
    if foot is not None:
        return {f: _rect_sole(model, x, f, foot) for f in frames}
    if urdf is None:
        raise InvalidInputError(
            f"scenario {scenario.name!r}: no sole size known; pass urdf=<URDF with collision "
            "boxes on the feet> or foot=FootSize(back, front, half_width)"
        )
    boxes = collision_boxes(urdf)
    return {f: _box_sole(model, x, f, boxes) for f in frames}


def support_polygon(soles: dict[str, np.ndarray]) -> np.ndarray:
    """Support polygon (h, 2) [m]: the convex hull of the soles, counter-clockwise."""
    return convex_hull(np.vstack(list(soles.values())))


# --------------------------------------------------------------------------- figures
def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _groups(scenario: Scenario, points: Sequence[GroundPointLike]) -> tuple[list, dict]:
    """Per point its group; and the colour of each group (by first appearance)."""
    groups = [binding_group(binding_limits(scenario, p.goal, p.configuration)) for p in points]
    colours: dict = {}
    for g in groups:
        if g not in colours:
            colours[g] = "0.5" if not g else _GROUP_COLORS[len(colours) % len(_GROUP_COLORS)]
    return groups, colours


def ground_region_figure(
    scenario: Scenario,
    points: Sequence[GroundPointLike],
    reference: Any = None,
    support: dict[str, np.ndarray] | None = None,
) -> Figure:
    """Draw the CoM ground region of a standing scenario.

    Parameters
    ----------
    scenario : a standing scenario (a :class:`~qpcom.robot.RobotModel`).
    points : traced points in goal order, each with ``goal`` (2,), ``configuration``
        (nq,) and ``status`` (the :class:`~qpcom.region.spatial.GroundPoint` s of
        :func:`~qpcom.region.spatial.trace_ground`); points whose status is not
        ``"converged"`` are ringed in red.
    reference : (k, 2) array-like, optional: reference border points [m], drawn as a
        dashed outline.
    support : soles ``{frame: (k, 2)}`` as :func:`sole_polygons` returns; default
        :func:`sole_polygons` of the scenario at its start.

    Returns
    -------
    Figure
        One Axes (x forward, y left, equal scale) with, as artists: the region's outline
        (a :class:`~matplotlib.patches.Polygon` labelled ``"region"``), the support
        polygon (``"support polygon"``), each sole (``"sole <frame>"``), the points
        coloured by binding group (one legend entry per group), the start CoM
        (``"start CoM"``) and, if given, the reference outline (``"reference"``).

    Raises
    ------
    InvalidInputError
        Not a spatial scenario, or no point.
    """
    model = _robot(scenario)
    if len(points) == 0:
        raise InvalidInputError("points: expected at least one traced point, got none")
    soles = sole_polygons(scenario) if support is None else support
    hull = support_polygon(soles)
    coms = np.array([model.com(p.configuration)[:2] for p in points])
    goals = np.array([np.asarray(p.goal, dtype=float) for p in points])
    start = model.com(scenario.q0)[:2]
    groups, colours = _groups(scenario, points)

    fig = _figure((11.0, 6.2))
    gs = fig.add_gridspec(1, 2, width_ratios=(1.45, 1.0))
    ax = fig.add_subplot(gs[0, 0])
    side = fig.add_subplot(gs[0, 1])
    side.set_axis_off()
    ax.add_patch(
        Polygon(
            coms,
            closed=True,
            facecolor=_REGION_FILL,
            edgecolor="0.35",
            lw=1.0,
            label="region",
            zorder=1,
        )
    )
    if reference is not None:
        ref = np.asarray(reference, dtype=float).reshape(-1, 2)
        ref = ref[np.all(np.isfinite(ref), axis=1)]
        ax.add_line(
            Line2D(
                *np.vstack([ref, ref[:1]]).T,
                ls="--",
                lw=1.0,
                color="k",
                label="reference",
                zorder=2,
            )
        )
    ax.add_patch(
        Polygon(
            hull,
            closed=True,
            facecolor=_SUPPORT_COLOR,
            edgecolor=_SOLE_EDGE,
            lw=0.8,
            alpha=0.8,
            label="support polygon",
            zorder=3,
        )
    )
    for name, sole in soles.items():
        ax.add_patch(
            Polygon(
                sole,
                closed=True,
                fill=False,
                edgecolor=_SOLE_EDGE,
                lw=1.2,
                label=f"sole {name}",
                zorder=4,
            )
        )
    ax.plot(
        goals[:, 0], goals[:, 1], ls="none", marker="x", ms=4, color="0.6", label="goals", zorder=2
    )
    for c, g in zip(coms, goals):
        ax.add_line(Line2D([c[0], g[0]], [c[1], g[1]], lw=0.5, color="0.8", zorder=1.5))
    for grp, colour in colours.items():
        idx = [i for i, g in enumerate(groups) if g == grp]
        ax.plot(
            coms[idx, 0],
            coms[idx, 1],
            mfc=colour,
            label=group_label(grp, scenario.name),
            zorder=5,
            **_POINT_STYLE,
        )
    failed = [i for i, p in enumerate(points) if p.status != "converged"]
    if failed:
        ax.plot(coms[failed, 0], coms[failed, 1], label="not converged", zorder=5.5, **_RING_STYLE)
    for i, c in enumerate(coms):
        d = c - start
        d = d / (np.linalg.norm(d) or 1.0)
        ax.annotate(
            str(i),
            c,
            xytext=(9 * d[0], 9 * d[1]),
            textcoords="offset points",
            ha="center",
            va="center",
            fontsize=7,
            color="0.25",
            zorder=6,
        )
    ax.plot(
        [start[0]],
        [start[1]],
        ls="none",
        marker="*",
        ms=13,
        mfc="k",
        mec="w",
        label="start CoM",
        zorder=7,
    )

    area, sup = polygon_area(coms), polygon_area(hull)
    ax.set_title(
        f"{scenario.name}: CoM ground region, soles held ({len(points)} goals "
        f"{np.linalg.norm(goals - start, axis=1).mean():.2g} m around the start)\n"
        f"region {area:.3g} m², support polygon {sup:.3g} m² (×{area / sup:.0f})",
        fontsize=10,
    )
    ax.set_xlabel("x (forward) [m]")
    ax.set_ylabel("y (left) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.04)
    ax.grid(True, lw=0.3, color="0.88")
    geometry = [
        Patch(facecolor=_REGION_FILL, edgecolor="0.35", label="CoM region (traced)"),
        Patch(facecolor=_SUPPORT_COLOR, edgecolor=_SOLE_EDGE, label="support polygon, soles"),
        Line2D([], [], ls="none", marker="*", ms=10, mfc="k", mec="w", label="start CoM"),
        Line2D([], [], ls="none", marker="x", ms=4, color="0.6", label="goals"),
    ]
    if reference is not None:
        geometry.insert(1, Line2D([], [], ls="--", lw=1.0, color="k", label="reference"))
    if failed:
        geometry.append(Line2D([], [], label=f"not converged ({len(failed)})", **_RING_STYLE))
    side.add_artist(side.legend(handles=geometry, fontsize=7.5, loc="upper left"))
    binding = [
        Line2D(
            [],
            [],
            mfc=colour,
            label=f"{group_label(grp, scenario.name)} ({sum(g == grp for g in groups)})",
            **_POINT_STYLE,
        )
        for grp, colour in colours.items()
    ]
    side.legend(
        handles=binding,
        title=f"limits that bind (λ ≥ {BINDING_FRACTION:g} max λ), number of points",
        fontsize=7.5,
        title_fontsize=8,
        loc="lower left",
        alignment="left",
    )
    return fig


def _skeleton(model: RobotModel, x: np.ndarray, frames: Sequence[str]) -> tuple[np.ndarray, list]:
    """Joint origins (njoints-1, 3) and segments ``(a, b)`` (3,) between them and to ``frames``.

    Segments join each joint's origin to its parent's (the root joint's parent, the
    world, is left out) and each of ``frames`` to its joint's origin.
    """
    pin = load_pinocchio()
    m = model.model
    data = m.createData()
    pin.framesForwardKinematics(m, data, model.configuration(x))
    origins = np.array([np.asarray(data.oMi[j].translation, dtype=float) for j in range(m.njoints)])
    segs = [
        (origins[int(m.parents[j])], origins[j]) for j in range(2, m.njoints) if m.parents[j] > 0
    ]
    for name in frames:
        fid = model.frame_id(name)
        j = int(m.frames[fid].parentJoint)
        if j > 0:
            segs.append((origins[j], np.asarray(data.oMf[fid].translation, dtype=float)))
    return origins[1:], segs


def _joint_at_limit(model: RobotModel, x: np.ndarray) -> np.ndarray:
    """Per joint 1.. of the Pinocchio model: is one of its chart coordinates on a limit."""
    at_lo, at_hi = limit_masks(x, model.lower, model.upper, LIMIT_ATOL)
    on = at_lo | at_hi
    m = model.model
    return np.array(
        [
            bool(on[m.joints[j].idx_v : m.joints[j].idx_v + m.joints[j].nv].any())
            for j in range(1, m.njoints)
        ]
    )


def posture_figure(
    model: RobotModel,
    configurations: Sequence[Any],
    *,
    titles: Sequence[str] | None = None,
    frames: Sequence[str] = (),
    soles: dict[str, np.ndarray] | None = None,
    ground: float | None = None,
) -> Figure:
    """Draw postures of a spatial figure in 3-D, one panel each, in the paper's style.

    Segments join the joint origins (grey; joints with a coordinate on a limit are red
    dots), the CoM is a black square with a dashed drop line to its ground projection
    (an open square), the soles are outlined on the ground. Every panel has equal
    scales on its three axes and looks across the lean: the camera's azimuth is the
    ground direction from the held frames' mean (the first posture's CoM without
    ``frames``) to the CoM, minus 90°, plus :data:`VIEW_OBLIQUE`.

    Parameters
    ----------
    model : the figure (a :class:`~qpcom.robot.RobotModel`).
    configurations : up to :data:`MAX_POSTURES` configurations (nq,) or chart
        coordinates (nv,).
    titles : one per configuration, optional.
    frames : frames joined to their joint's origin (the held soles, end effectors).
    soles : ``{frame: (k, 2)}`` ground polygons (:func:`sole_polygons`), optional.
    ground : height of the ground [m]; default the lowest of ``frames`` in the first
        configuration, else 0.

    Returns
    -------
    Figure
        One :class:`~mpl_toolkits.mplot3d.axes3d.Axes3D` per configuration.

    Raises
    ------
    InvalidInputError
        A planar model, no configuration or more than :data:`MAX_POSTURES`, or titles
        of another length.
    """
    if not isinstance(model, RobotModel):
        raise InvalidInputError(
            f"model: expected a spatial RobotModel, got {type(model).__name__} "
            "(draw planar postures with qpcom.viz.drawing.draw_posture)"
        )
    qs = [model.check_posture(q, f"configurations[{i}]") for i, q in enumerate(configurations)]
    if not 1 <= len(qs) <= MAX_POSTURES:
        raise InvalidInputError(
            f"configurations: expected 1 to {MAX_POSTURES} configurations, got {len(qs)}"
        )
    if titles is not None and len(titles) != len(qs):
        raise InvalidInputError(f"titles: expected {len(qs)} titles, got {len(titles)}")
    drawn = [_skeleton(model, x, frames) for x in qs]
    if ground is None:
        ground = min(float(model.frame_pose(qs[0], f)[2, 3]) for f in frames) if frames else 0.0
    sole_pts = [np.c_[p, np.full(len(p), ground)] for p in (soles or {}).values()]
    base = (
        np.mean([model.frame_pose(qs[0], f)[:3, 3] for f in frames], axis=0)
        if frames
        else model.com(qs[0])
    )
    ncol = 2 if len(qs) == 4 else min(3, len(qs))
    nrow = math.ceil(len(qs) / ncol)
    fig = _figure((4.6 * ncol, 3.3 * nrow + 0.5))
    for i, (x, (origins, segs)) in enumerate(zip(qs, drawn)):
        ax = fig.add_subplot(nrow, ncol, i + 1, projection="3d")
        c = model.com(x)
        pts = np.vstack([origins, *sole_pts, [[c[0], c[1], ground]]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.04 * float((hi - lo).max())
        lo, hi = lo - pad, hi + pad
        for a, b in segs:
            ax.plot(*np.c_[a, b], color="0.3", lw=1.6, solid_capstyle="round")
        lim = _joint_at_limit(model, x)
        ax.scatter(*origins[~lim].T, s=6, color="0.3", depthshade=False)
        ax.scatter(*origins[lim].T, s=18, color=LIMIT_COLOR, depthshade=False)
        for sole in (soles or {}).values():
            verts = [np.c_[sole, np.full(len(sole), ground)]]
            ax.add_collection3d(
                Poly3DCollection(verts, facecolor=_SUPPORT_COLOR, edgecolor=_SOLE_EDGE, lw=0.8)
            )
        ax.plot([c[0], c[0]], [c[1], c[1]], [c[2], ground], ls="--", lw=0.8, color="k")
        ax.scatter([c[0]], [c[1]], [c[2]], marker="s", s=42, color="k", depthshade=False)
        ax.scatter(
            [c[0]],
            [c[1]],
            [ground],
            marker="s",
            s=30,
            facecolors="none",
            edgecolors="k",
            depthshade=False,
        )
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(hi - lo), zoom=1.2)
        lean = c[:2] - base[:2]
        heading = math.degrees(math.atan2(lean[1], lean[0])) if np.linalg.norm(lean) > 0.01 else 0.0
        ax.view_init(elev=VIEW_ELEVATION, azim=heading - 90.0 + VIEW_OBLIQUE)
        for axis, span in zip((ax.xaxis, ax.yaxis, ax.zaxis), hi - lo):
            axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
            axis.set_major_locator(MaxNLocator(max(2, min(5, int(6 * span / (hi - lo).max())))))
        ax.set_xlabel("x [m]", fontsize=7, labelpad=-4)
        ax.set_ylabel("y [m]", fontsize=7, labelpad=-4)
        ax.set_zlabel("z [m]", fontsize=7, labelpad=-7)
        ax.tick_params(labelsize=6, pad=-1)
        if titles is not None:
            ax.set_title(titles[i], fontsize=8)
    fig.legend(
        handles=[
            Line2D([], [], color="0.3", lw=1.6, marker="o", ms=3, label="segments, joints"),
            Line2D(
                [], [], ls="none", marker="o", ms=5, color=LIMIT_COLOR, label="joint on a limit"
            ),
            Line2D([], [], ls="none", marker="s", ms=6, color="k", label="CoM"),
            Line2D(
                [],
                [],
                ls="--",
                marker="s",
                ms=5,
                mfc="none",
                color="k",
                label="its ground projection",
            ),
            Patch(facecolor=_SUPPORT_COLOR, edgecolor=_SOLE_EDGE, label="soles (held)"),
        ],
        loc="outside lower center",
        ncol=5,
        fontsize=7.5,
    )
    return fig


def _direction(d: np.ndarray) -> str:
    """Return the compass word of a ground displacement: forward (+x), left (+y), back, right."""
    words = (
        "forward",
        "forward left",
        "left",
        "back left",
        "back",
        "back right",
        "right",
        "forward right",
    )
    return words[int(round(math.atan2(d[1], d[0]) / (math.pi / 4))) % 8]


def _extreme_points(coms: np.ndarray, start: np.ndarray, k: int) -> list[int]:
    """Return the indices of ``k`` points spread evenly by angle around the start."""
    d = coms - start
    ang = np.arctan2(d[:, 1], d[:, 0])
    order = np.argsort(ang)
    step = len(order) / k
    picks = [int(order[int(round(i * step)) % len(order)]) for i in range(k)]
    return sorted(set(picks))


def standing_figures(
    scenario: Scenario,
    out_dir: str | Path,
    points: Sequence[GroundPointLike] | None = None,
    *,
    goals: int = 16,
    radius: float = 1.0,
    postures: int = 4,
    reference: Any = None,
) -> list[Path]:
    """Trace (or take) a standing scenario's border points and save both figures as PNG.

    Parameters
    ----------
    scenario : a standing scenario.
    out_dir : folder of ``<name>-ground.png`` and ``<name>-postures.png`` (created).
    points : traced points; default :func:`~qpcom.region.spatial.trace_ground` of the
        radial protocol with ``goals`` and ``radius`` (cic-active).
    postures : how many border postures to draw, spread around the start CoM.
    reference : (k, 2) reference border points for :func:`ground_region_figure`.

    Returns
    -------
    The two paths written.
    """
    model = _robot(scenario)
    postures = check_int("postures", postures, minimum=1)
    if points is None:
        points = trace_ground(scenario, K=goals, radius=radius)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    soles = sole_polygons(scenario)
    paths = [out / f"{scenario.name}-ground.png", out / f"{scenario.name}-postures.png"]
    fig = ground_region_figure(scenario, points, reference, soles)
    fig.savefig(paths[0])
    coms = np.array([model.com(p.configuration)[:2] for p in points])
    start = model.com(scenario.q0)[:2]
    picks = _extreme_points(coms, start, min(postures, MAX_POSTURES, len(points)))
    titles = [
        f"point {i} ({_direction(coms[i] - start)}): CoM {np.linalg.norm(coms[i] - start):.2f} m "
        "from the start\n"
        + group_label(
            binding_group(binding_limits(scenario, points[i].goal, points[i].configuration)),
            scenario.name,
        )
        for i in picks
    ]
    fig = posture_figure(
        model,
        [points[i].configuration for i in picks],
        titles=titles,
        frames=held_frames(scenario),
        soles=soles,
    )
    fig.savefig(paths[1])
    return paths
