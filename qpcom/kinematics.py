"""Jacobians (and the second derivatives the Newton finish needs) of a planar tree.

Notation: ``z x (x, y) = (-y, x)`` is the planar cross product with the joint axis.

Kinetic (CoM) Jacobian, paper eq. (7), column ``j``::

    J_G[:, j] = (m_aj / m) * z x (G_aj - O_j) = z x T_j

where ``m_aj``, ``G_aj`` are the mass and centre of mass of the augmented body of joint
``j`` and ``T_j = (m_aj / m)(G_aj - O_j)`` is the subtree sum of the per-body vectors of
:class:`qpcom.model.Frames` (the two forms are equal; the second avoids subtracting
large world coordinates). Effector position Jacobian, column ``j``::

    J_E[:, j] = z x (E - O_j)   for j carrying the effector, 0 otherwise.

Second derivatives: with ``phi_k`` the absolute angles, ``G = base + sum_k R(phi_k) a_k``
so ``d2G / dq_i dq_j = -T_d`` where ``d`` is the deeper of ``i`` and ``j`` when one
carries the other, and ``0`` otherwise; for an effector, ``-(E - O_d)`` on its ancestors.
"""

from __future__ import annotations

import numpy as np

from qpcom.model import Frames, PlanarTree

__all__ = [
    "kinetic_jacobian",
    "kinetic_jacobian_augmented",
    "effector_point",
    "effector_jacobian",
    "com_hessian_contracted",
    "effector_hessian_contracted",
]


def _cross_z(v: np.ndarray) -> np.ndarray:
    """``z x v`` for the rows of ``v`` (n, 2), returned as the columns of a (2, n) array."""
    out = np.empty((2, v.shape[0]))
    np.negative(v[:, 1], out=out[0])
    out[1] = v[:, 0]
    return out


def kinetic_jacobian(frames: Frames) -> np.ndarray:
    """Kinetic Jacobian ``J_G`` (2, n) [length/rad] from the subtree sums of ``frames``."""
    return _cross_z(frames.subtree)


def kinetic_jacobian_augmented(model: PlanarTree, q) -> np.ndarray:
    """Kinetic Jacobian built literally from augmented bodies, paper eq. (7).

    ``J_G[:, j] = (m_aj / m) z x (G_aj - O_j)``. Slower than :func:`kinetic_jacobian`; kept
    as the paper's own construction, and tested equal to it.
    """
    ma, ga = model.augmented_bodies(q)
    origins = model.frames(q).origins
    return _cross_z((ma / model.total_mass)[:, None] * (ga - origins))


def effector_point(model: PlanarTree, frames: Frames, body: int, point: np.ndarray) -> np.ndarray:
    """World position of ``point`` (body frame) on ``body``, shape (2,)."""
    c, s = frames.cos[body], frames.sin[body]
    return frames.origins[body] + np.array(
        [c * point[0] - s * point[1], s * point[0] + c * point[1]]
    )


def effector_jacobian(
    model: PlanarTree, frames: Frames, body: int, point: np.ndarray
) -> np.ndarray:
    """Position Jacobian (2, n) of an effector point [length/rad]."""
    e = effector_point(model, frames, body, point)
    arm = (e - frames.origins) * model.ancestors[body][:, None]
    return _cross_z(arm)


def com_hessian_contracted(model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray:
    """``sum_d r_d * d2G_d / dq dq``, shape (n, n): the curvature term of ``½|G - g|²``.

    Parameters
    ----------
    r : (2,)
        Weights, usually the residual ``G(q) - g``.
    """
    s = frames.subtree @ r  # T_j . r
    if model.is_chain:
        return -s[model.deeper]
    return np.where(model.related, -s[model.deeper], 0.0)


def effector_hessian_contracted(
    model: PlanarTree, frames: Frames, body: int, point: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """``sum_d r_d * d2E_d / dq dq`` (n, n) for an effector point on ``body``."""
    e = effector_point(model, frames, body, point)
    s = (e - frames.origins) @ r
    mask = model.ancestors[body]
    return np.where(model.related, -s[model.deeper], 0.0) * np.outer(mask, mask)
