"""Forward kinematics, Jacobians and second derivatives of a planar tree.

Notation: ``z x (x, y) = (-y, x)`` is the planar cross product with the joint axis;
rotations are unit complex numbers ``exp(i phi)``. With ``phi_k`` the absolute angle of
body ``k`` (the sum of the joint angles of its ancestors and itself) and ``a_k`` its
mass-weighted CoM lever (:attr:`qpcom.model.PlanarTree.com_lever`),

    G = G_0 + sum_k u_k,   u_k = R(phi_k) a_k,   T_j = sum_{k in subtree(j)} u_k,

with ``G_0`` the base plus the roots' joint offsets weighted by their augmented masses
(:attr:`qpcom.model.PlanarTree.com_origin`).

Kinetic (CoM) Jacobian, paper eq. (7), column ``j``::

    J_G[:, j] = (m_aj / m) * z x (G_aj - O_j) = z x T_j

where ``m_aj``, ``G_aj`` are the mass and centre of mass of the augmented body of joint
``j`` (the two forms are equal; the second avoids subtracting large world coordinates).
Effector position Jacobian, column ``j``::

    J_E[:, j] = z x (E - O_j)   for j carrying the effector, 0 otherwise.

Second derivatives: ``d2G / dq_i dq_j = -T_d`` where ``d`` is the deeper of ``i`` and
``j`` when one carries the other, and ``0`` otherwise; for an effector, ``-(E - O_d)``
on its ancestors.

The kernels :func:`body_angles`, :func:`com_terms` and :func:`subtree_sums` take one
posture ``(n,)`` or a stack ``(K, n)``: the step driver and the batched kernel share
them, so the CoM kinematics of the library is written once (the independent reference
region keeps its own on purpose).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the model imports this module; the kernels only read its arrays
    from qpcom.model import PlanarTree

__all__ = [
    "Frames",
    "body_angles",
    "com_terms",
    "subtree_sums",
    "kinetic_jacobian",
    "kinetic_jacobian_augmented",
    "effector_point",
    "effector_jacobian",
    "com_hessian_contracted",
    "effector_hessian_contracted",
]


def body_angles(model: PlanarTree, q: np.ndarray) -> np.ndarray:
    """Absolute body angles ``phi`` [rad], shape of ``q``: (n,) or (K, n).

    A cumulative sum for a chain, one product with the ancestor matrix for a tree.
    """
    if model.is_chain:
        return q.cumsum(-1)
    return q @ model.ancestors.T


def com_terms(model: PlanarTree, q: np.ndarray) -> np.ndarray:
    """Per-body CoM contributions ``u_k = R(phi_k) a_k`` as complex numbers, (n,) or (K, n).

    The centre of mass is ``model.com_origin + u.sum(axis=-1)`` [length].
    """
    return model.com_lever * np.exp(1j * body_angles(model, q))


def subtree_sums(model: PlanarTree, u: np.ndarray) -> np.ndarray:
    """Subtree sums ``T_j = sum of u_k over the subtree of j`` (complex), shape of ``u``.

    The kinetic Jacobian column ``j`` is ``z x T_j``: ``(-Im T_j, Re T_j)``.
    """
    if model.is_chain:
        return u[..., ::-1].cumsum(axis=-1)[..., ::-1]
    return u @ model.ancestors


class Frames:
    """Forward kinematics of one posture (Pinocchio's "data" for a planar tree).

    The quantities the CoM needs (``phi``, ``com``) are computed at once; the others on
    first access and then kept, so a trial posture whose only use is its CoM pays for
    nothing else.

    Attributes
    ----------
    q : (n,) joint angles [rad]
    phi : (n,) absolute body angles [rad]
    com : (2,) total centre of mass ``G`` [length]
    com_complex : complex, the same as ``G_x + i G_y``
    cos, sin : (n,) cosine and sine of ``phi``
    origins : (n, 2) joint origins ``O_i`` [length]
    u : (n, 2) per-body CoM contributions ``R(phi_k) a_k`` [length]
    subtree : (n, 2) ``T_j``, the subtree sums of ``u`` [length]
    com_jacobian : (2, n) kinetic Jacobian ``z x T_j`` [length/rad]
    """

    __slots__ = ("model", "q", "phi", "com_complex", "_com", "_rot", "_u", "_t", "_subtree",
                 "_jacobian", "_origins")  # fmt: skip

    def __init__(self, model: PlanarTree, q: np.ndarray):
        self.model = model
        self.q = q
        self.phi = body_angles(model, q)
        self._rot = np.exp(1j * self.phi)
        self._u = model.com_lever * self._rot
        self.com_complex = model.com_origin + complex(self._u.sum())
        # Computed on first use and kept (plain caching: the CoM alone is the hot path).
        self._com: np.ndarray | None = None
        self._t: np.ndarray | None = None
        self._subtree: np.ndarray | None = None
        self._jacobian: np.ndarray | None = None
        self._origins: np.ndarray | None = None

    @property
    def com(self) -> np.ndarray:
        """(2,) total centre of mass ``G`` [length]."""
        if self._com is None:
            g = self.com_complex
            self._com = np.array((g.real, g.imag))
        return self._com

    def _subtree_complex(self) -> np.ndarray:
        if self._t is None:
            self._t = subtree_sums(self.model, self._u)
        return self._t

    @property
    def subtree(self) -> np.ndarray:
        """(n, 2) subtree sums ``T_j`` [length]."""
        if self._subtree is None:
            t = np.ascontiguousarray(self._subtree_complex())
            self._subtree = t.view(float).reshape(-1, 2)
        return self._subtree

    @property
    def com_jacobian(self) -> np.ndarray:
        """(2, n) kinetic Jacobian ``J_G`` of paper eq. (7) [length/rad]."""
        if self._jacobian is None:
            t = self._subtree_complex()
            J = np.empty((2, t.shape[0]))
            np.negative(t.imag, out=J[0])
            J[1] = t.real
            self._jacobian = J
        return self._jacobian

    @property
    def cos(self) -> np.ndarray:
        """(n,) ``cos(phi)``."""
        return self._rot.real.copy()

    @property
    def sin(self) -> np.ndarray:
        """(n,) ``sin(phi)``."""
        return self._rot.imag.copy()

    @property
    def u(self) -> np.ndarray:
        """(n, 2) per-body CoM contributions [length]."""
        return self._u.view(float).reshape(-1, 2)

    @property
    def origins(self) -> np.ndarray:
        """(n, 2) joint origins ``O_i`` in world coordinates [length]."""
        if self._origins is not None:
            return self._origins
        model = self.model
        rot = self._rot
        if model.is_chain:
            parent_rot = np.empty_like(rot)
            parent_rot[0] = 1.0
            parent_rot[1:] = rot[:-1]
            o = np.cumsum(parent_rot * model.offset_complex)
        else:
            parent_rot = np.where(model.parents >= 0, rot[model.parents], 1.0)
            o = model.ancestors @ (parent_rot * model.offset_complex)
        o = o + model.base_complex
        self._origins = o.view(float).reshape(-1, 2)
        return self._origins

    def __repr__(self) -> str:
        """Short description with the CoM."""
        return f"<Frames n={self.q.shape[0]} com={self.com.tolist()}>"


def _cross_z(v: np.ndarray) -> np.ndarray:
    """``z x v`` for the rows of ``v`` (n, 2), returned as the columns of a (2, n) array."""
    out = np.empty((2, v.shape[0]))
    np.negative(v[:, 1], out=out[0])
    out[1] = v[:, 0]
    return out


def kinetic_jacobian(frames: Frames) -> np.ndarray:
    """Kinetic Jacobian ``J_G`` (2, n) [length/rad] from the subtree sums of ``frames``."""
    return frames.com_jacobian


def kinetic_jacobian_augmented(model: PlanarTree, q: np.ndarray) -> np.ndarray:
    """Kinetic Jacobian built literally from augmented bodies, paper eq. (7).

    ``J_G[:, j] = (m_aj / m) z x (G_aj - O_j)``, shape (2, n) [length/rad]. Slower than
    :func:`kinetic_jacobian`; kept as the paper's own construction, and tested equal to it.
    """
    ma, ga = model.augmented_bodies(q)
    origins = model.frames(q).origins
    return _cross_z((ma / model.total_mass)[:, None] * (ga - origins))


def effector_point(model: PlanarTree, frames: Frames, body: int, point: np.ndarray) -> np.ndarray:
    """World position (2,) [length] of ``point`` (body frame) on ``body``."""
    c, s = frames.cos[body], frames.sin[body]
    return frames.origins[body] + np.array(
        [c * point[0] - s * point[1], s * point[0] + c * point[1]]
    )


def effector_jacobian(
    model: PlanarTree, frames: Frames, body: int, point: np.ndarray
) -> np.ndarray:
    """Position Jacobian (2, n) [length/rad] of an effector point."""
    e = effector_point(model, frames, body, point)
    arm = (e - frames.origins) * model.ancestors[body][:, None]
    return _cross_z(arm)


def com_hessian_contracted(model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray:
    """``sum_d r_d * d2G_d / dq dq``, shape (n, n): the curvature term of ``½|G - g|²``.

    Parameters
    ----------
    model : PlanarTree
        The figure.
    frames : Frames
        Its kinematics at the posture.
    r : (2,) array
        Weights [length], usually the residual ``G(q) - g``.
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
