"""Planar figures written as URDF: the check of the spatial path on the paper's arms.

:func:`planar_urdf` writes a :class:`~qpcom.model.PlanarTree` as a URDF whose joints turn
about ``z``, so that :meth:`RobotModel.from_urdf <qpcom.robot.RobotModel.from_urdf>` (a
fixed base) moves in the plane ``z = 0`` exactly as the tree does:

- body ``i`` is the link ``<name_i>_link`` moved by the revolute joint ``name_i`` (the
  tree's joint name) about ``z``; its origin is ``offsets[i]`` in the parent's link (the
  root link ``base`` for a root body, shifted by the tree's ``base``);
- the body's segment mass ``masses[i]`` is the link's inertial at ``coms[i]``, each point
  mass a massive child link ``<name_i>_point<k>`` on a fixed joint at its point (Pinocchio
  merges it into the body); inertia tensors are zero (only centres of mass matter here);
- the tip ``(L_i, 0)`` of every body is a massless child link ``<name_i>_tip`` on a fixed
  joint (a frame for :class:`~qpcom.tasks.FrameTask`);
- finite limits are the joint's ``<limit>``; a joint unlimited both ways is
  ``continuous`` (its configuration is ``cos, sin``: the chart coordinate is its angle in
  ``(-π, π)``), one unlimited one way gets ``±1e300`` (no limit for qpcom, see
  :data:`~qpcom.robot.LIMIT_INFINITY`).

Effort and velocity limits are not modelled: the URDF says 0.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.model import PlanarTree

__all__ = ["planar_urdf", "link_name", "tip_frame", "UNBOUNDED"]

UNBOUNDED = 1e300
"""The value written for the infinite side of a one-sided joint limit (qpcom: no limit)."""


def _num(v: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(v))


def _xyz(x: float, y: float) -> str:
    return f"{_num(x)} {_num(y)} 0"


def link_name(tree: PlanarTree, body: int) -> str:
    """Return the URDF link of ``body`` (``<joint name>_link``)."""
    return f"{tree.names[tree.body_index(body)]}_link"


def tip_frame(tree: PlanarTree, body: int = -1) -> str:
    """Return the URDF frame at the tip ``(L_body, 0)`` of ``body`` (default the last)."""
    return f"{tree.names[tree.body_index(body)]}_tip"


def planar_urdf(tree: PlanarTree, name: str = "planar") -> str:
    """Return the URDF text of a planar tree (see the module docstring).

    Parameters
    ----------
    tree : PlanarTree
        The figure; its joint names become the URDF joints.
    name : str
        The robot's name.

    Returns
    -------
    str
        The URDF document.

    Raises
    ------
    InvalidInputError
        ``tree`` is not a planar tree, or a joint name makes a link named ``base``
        (a tree's joint names are distinct: the model refuses twins).
    """
    if not isinstance(tree, PlanarTree):
        raise InvalidInputError(f"tree: expected a PlanarTree, got {type(tree).__name__}")
    if "base" in (f"{nm}{s}" for nm in tree.names for s in ("_link", "_tip")):
        raise InvalidInputError("tree: a joint name makes a link named 'base'")
    zero_inertia = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'

    def inertial(mass: float, x: float, y: float) -> str:
        return (
            f'<inertial><mass value="{_num(mass)}"/><origin xyz="{_xyz(x, y)}" rpy="0 0 0"/>'
            f"{zero_inertia}</inertial>"
        )

    def fixed(parent: str, child: str, x: float, y: float) -> str:
        return (
            f'  <joint name={quoteattr(child + "_joint")} type="fixed">'
            f'<origin xyz="{_xyz(x, y)}" rpy="0 0 0"/><parent link={quoteattr(parent)}/>'
            f"<child link={quoteattr(child)}/></joint>"
        )

    lines = [f"<robot name={quoteattr(name)}>", '  <link name="base"/>']
    for i in range(tree.n):
        joint = tree.names[i]
        link = f"{joint}_link"
        p = int(tree.parents[i])
        parent = "base" if p < 0 else f"{tree.names[p]}_link"
        ox, oy = tree.offsets[i] + (tree.base if p < 0 else 0.0)
        lo, hi = float(tree.lower[i]), float(tree.upper[i])
        if np.isinf(lo) and np.isinf(hi):
            kind, limit = "continuous", ""
        else:
            lo_s = _num(lo) if np.isfinite(lo) else _num(-UNBOUNDED)
            hi_s = _num(hi) if np.isfinite(hi) else _num(UNBOUNDED)
            kind = "revolute"
            limit = f'<limit lower="{lo_s}" upper="{hi_s}" effort="0" velocity="0"/>'
        body = inertial(tree.masses[i], *tree.coms[i]) if tree.masses[i] > 0 else ""
        lines.append(f"  <link name={quoteattr(link)}>{body}</link>")
        lines.append(
            f"  <joint name={quoteattr(joint)} type={quoteattr(kind)}>"
            f'<origin xyz="{_xyz(ox, oy)}" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            f"<parent link={quoteattr(parent)}/><child link={quoteattr(link)}/>{limit}</joint>"
        )
        tip = f"{joint}_tip"
        lines.append(f"  <link name={quoteattr(tip)}/>")
        lines.append(fixed(link, tip, tree.lengths[i], 0.0))
    counts = [0] * tree.n
    for pm in tree.point_masses:
        b = pm.body
        child = f"{tree.names[b]}_point{counts[b]}"
        counts[b] += 1
        lines.append(f"  <link name={quoteattr(child)}>{inertial(pm.mass, 0.0, 0.0)}</link>")
        lines.append(fixed(f"{tree.names[b]}_link", child, *pm.point))
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
