"""Articulated figures: planar trees of revolute joints and their forward kinematics.

A figure is a tree of ``n`` rigid bodies. Body ``i`` is moved by revolute joint ``i``
whose origin ``O_i`` sits at ``offset_i`` in the frame of its parent body (the base frame
for a root body); by default a child is attached at the tip ``(L_parent, 0)`` of its
parent. Joint angles are relative: the absolute angle of body ``k`` is

    phi_k = sum of q_j over the ancestors j of k and k itself

(counter-clockwise positive, radians). The tree is stored parents-first
(``parent[i] < i``), which makes "ancestor" an index order and lets every quantity be
computed with one matrix product, or for a chain with one cumulative sum.

Mass model (SPEC section 1): body ``k`` has mass ``m_k`` at local centre of mass ``c_k``,
plus any point masses fixed on it; they are lumped into one mass ``M_k`` at one local
point. With ``ma_k`` the mass of the augmented body of joint ``k`` (``k`` and all it
carries), the total CoM is

    G = G_0 + sum_k R(phi_k) a_k,   a_k = (M_k c_k + sum_{c child of k} ma_c offset_c) / m,
    G_0 = base + sum_{r root} ma_r offset_r / m

and the per-body world vectors ``u_k = R(phi_k) a_k`` and their subtree sums
``T_j = sum_{k in subtree(j)} u_k`` give the kinetic Jacobian and its Hessian
(:mod:`qpcom.kinematics`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qpcom.errors import InvalidInputError
from qpcom.kinematics import (
    Frames,
    effector_jacobian,
    effector_point,
    kinetic_jacobian,
)
from qpcom.robot import RobotFrames, RobotModel
from qpcom.validation import as_float_array, check_finite_vector, check_positive

__all__ = [
    "PlanarTree",
    "PlanarChain",
    "PointMass",
    "KinematicModel",
    "KinematicFrames",
    "check_model",
]

_MIN_TOTAL_MASS = float(np.finfo(float).tiny)
"""Smallest total mass of a tree: below it (subnormal) its mass fractions are lost."""


def _joint_names(names: Sequence[str] | None, n: int) -> tuple[str, ...]:
    """``names`` as a tuple of ``n`` distinct strings (default ``"q1" … "qn"``)."""
    if names is None:
        return tuple(f"q{i + 1}" for i in range(n))
    try:
        if isinstance(names, (str, bytes)):
            raise TypeError  # (a string is a sequence of one-letter names: not meant)
        out = tuple(names)
    except TypeError:
        raise InvalidInputError(
            f"names: expected a sequence of {n} strings, got {names!r}"
        ) from None
    if len(out) != n:
        raise InvalidInputError(f"names: expected {n} names, got {len(out)}")
    bad = [v for v in out if not isinstance(v, str) or not v]
    if bad:
        raise InvalidInputError(f"names: expected non-empty strings, got {bad[0]!r}")
    if len(set(out)) != n:
        twice = sorted({v for v in out if out.count(v) > 1})
        raise InvalidInputError(f"names: expected distinct names, got {twice} more than once")
    return out


@dataclass(frozen=True)
class PointMass:
    """A point mass ``mass`` fixed at ``point`` (body frame) on body ``body``."""

    body: int
    point: tuple[float, float]
    mass: float


def _rotate(cos: np.ndarray, sin: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate the rows of ``vec`` (n, 2) by the angles whose cos/sin are given."""
    x, y = vec[:, 0], vec[:, 1]
    return np.column_stack((cos * x - sin * y, sin * x + cos * y))


class PlanarTree:
    """A planar tree of rigid bodies, each moved by one revolute joint.

    Parameters
    ----------
    parents : sequence of int, length n
        ``parents[i]`` is the body that carries body ``i``, or ``-1`` for a body attached
        to the base. Bodies are listed parents first: ``parents[i] < i``.
    lengths : sequence of float, length n
        Segment length of each body [length], ``>= 0``: the default attachment of its
        children, its default centre of mass (the midpoint) and effector point (the tip).
    masses : sequence of float, length n
        Segment masses, ``>= 0``; with the point masses the total must be ``> 0``.
    lower, upper : sequence of float, length n
        Joint limits [rad], ``lower <= upper``; ``-inf`` / ``+inf`` for unlimited.
    coms : (n, 2) array-like, optional
        Local centre of mass of each body in its own frame; default ``(L_i / 2, 0)``.
    offsets : (n, 2) array-like, optional
        Joint origin of each body in its parent's frame (world frame for a root);
        default ``(L_parent, 0)`` for a child and ``(0, 0)`` for a root.
    point_masses : sequence of PointMass or (body, (x, y), mass), optional
        Extra point masses fixed on bodies.
    base : (2,) array-like, optional
        Position of the base frame origin; default the world origin.
    names : sequence of str, optional
        Joint names for reports; default ``"q1" ... "qn"``.
    """

    dim = 2  # task-space dimension of a position; 3-D trees would set 3

    def __init__(
        self,
        parents: npt.ArrayLike,
        lengths: npt.ArrayLike,
        masses: npt.ArrayLike,
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
        *,
        coms=None,
        offsets=None,
        point_masses: Sequence = (),
        base=(0.0, 0.0),
        names: Sequence[str] | None = None,
    ):
        parents_arr = np.asarray(parents)
        if parents_arr.ndim != 1 or parents_arr.size == 0:
            raise InvalidInputError(
                f"parents: expected a non-empty 1-D sequence of ints, got shape {parents_arr.shape}"
            )
        n = parents_arr.shape[0]
        if not np.issubdtype(parents_arr.dtype, np.integer):
            raise InvalidInputError(f"parents: expected integers, got dtype {parents_arr.dtype}")
        for i, p in enumerate(parents_arr.tolist()):
            if not -1 <= p < i:
                raise InvalidInputError(
                    f"parents[{i}]: expected -1 (base) or a body index below {i} "
                    f"(bodies listed parents first), got {p}"
                )
        self.n = n
        self.parents = parents_arr.astype(np.intp)

        self.lengths = self._vector("lengths", lengths, n)
        if np.any(self.lengths < 0):
            raise InvalidInputError(
                f"lengths: expected values >= 0, got {self.lengths[self.lengths < 0].tolist()} "
                f"at index {np.flatnonzero(self.lengths < 0).tolist()}"
            )
        self.masses = self._vector("masses", masses, n)
        if np.any(self.masses < 0):
            raise InvalidInputError(
                f"masses: expected values >= 0, got {self.masses[self.masses < 0].tolist()} "
                f"at index {np.flatnonzero(self.masses < 0).tolist()}"
            )
        self.lower, self.upper = self._limits(lower, upper, n)
        self.base = check_finite_vector("base", base, 2)

        if coms is None:
            self.coms = np.column_stack((self.lengths / 2.0, np.zeros(n)))
        else:
            self.coms = self._matrix("coms", coms, n)
        if offsets is None:
            off = np.zeros((n, 2))
            has_parent = self.parents >= 0
            off[has_parent, 0] = self.lengths[self.parents[has_parent]]
            self.offsets = off
        else:
            self.offsets = self._matrix("offsets", offsets, n)

        self.point_masses = tuple(self._point_mass(i, pm) for i, pm in enumerate(point_masses))
        self.names = _joint_names(names, n)

        # Lump point masses into each body: mass M_k at local point c_k. Sizes so large
        # that a mass moment overflows are refused below, by name.
        with np.errstate(over="ignore", invalid="ignore"):
            lumped_mass = self.masses.copy()
            moment = self.masses[:, None] * self.coms
            for pm in self.point_masses:
                lumped_mass[pm.body] += pm.mass
                moment[pm.body] += pm.mass * np.asarray(pm.point)
            total = float(lumped_mass.sum())
            if not total >= _MIN_TOTAL_MASS:
                # (a subnormal total loses the mass fractions: the CoM comes out NaN)
                raise InvalidInputError(
                    f"masses: expected a total mass > 0 (segment and point masses) of at "
                    f"least {_MIN_TOTAL_MASS:.3g} (the smallest normal float), got {total:g}"
                )
            self.total_mass = total
            self.body_mass = lumped_mass
            with np.errstate(invalid="ignore", divide="ignore"):
                self.body_com = np.where(
                    lumped_mass[:, None] > 0, moment / lumped_mass[:, None], self.coms
                )

            # Ancestor matrix: A[k, j] = 1 when j is k or an ancestor of k.
            anc = np.zeros((n, n))
            for k in range(n):
                anc[k, k] = 1.0
                p = self.parents[k]
                if p >= 0:
                    anc[k] += anc[p]
            self.ancestors = anc
            self.is_chain = bool(np.array_equal(self.parents, np.arange(n) - 1))
            # Augmented-body masses ma_j = sum of M_k over the subtree of j.
            self.augmented_mass = anc.T @ lumped_mass
            # a_k in body frame: own moment plus each child's augmented mass at its offset.
            a = moment.copy()
            for c in range(n):
                p = self.parents[c]
                if p >= 0:
                    a[p] += self.augmented_mass[c] * self.offsets[c]
            lever = a / total
        self.com_lever = lever[:, 0] + 1j * lever[:, 1]
        """(n,) complex ``a_k``: body ``k``'s share of the CoM in its own frame [length]."""
        self.offset_complex = self.offsets[:, 0] + 1j * self.offsets[:, 1]
        self.base_complex = complex(self.base[0], self.base[1])
        if not (np.all(np.isfinite(lever)) and np.isfinite(total)):
            raise InvalidInputError(
                "lengths/masses: expected sizes whose mass moments are finite, got values "
                f"that overflow (largest length {self.lengths.max():g}, total mass {total:g})"
            )
        # A root's joint origin is fixed in the base frame: its augmented body's share of
        # the CoM moves with the joint angles about that origin, which does not rotate.
        roots = self.parents < 0
        root_shift = (self.augmented_mass[roots] @ self.offset_complex[roots]) / total
        self.com_origin = self.base_complex + complex(root_shift)
        """The CoM's constant part: ``base + sum over roots r of (m_ar / m) offset_r``."""
        # deeper[i, j] = the deeper of i and j when one is an ancestor of the other, else -1.
        idx = np.arange(n)
        deep = np.maximum.outer(idx, idx)
        shallow = np.minimum.outer(idx, idx)
        related = anc[deep, shallow] > 0
        self.deeper = np.where(related, deep, -1)
        self.related = related

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _vector(name: str, value, n: int) -> np.ndarray:
        arr = check_finite_vector(name, value)
        if arr.shape[0] != n:
            raise InvalidInputError(
                f"{name}: expected {n} values (one per body), got {arr.shape[0]}"
            )
        return arr

    @staticmethod
    def _matrix(name: str, value, n: int) -> np.ndarray:
        arr = as_float_array(name, value, f"({n}, 2) numbers")
        if arr.shape != (n, 2):
            raise InvalidInputError(f"{name}: expected shape ({n}, 2), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{name}: expected finite values, got NaN or inf")
        return arr

    @staticmethod
    def _limits(lower, upper, n: int) -> tuple[np.ndarray, np.ndarray]:
        lo = as_float_array("lower", lower, f"{n} joint limits")
        hi = as_float_array("upper", upper, f"{n} joint limits")
        for name, arr in (("lower", lo), ("upper", hi)):
            if arr.shape != (n,):
                raise InvalidInputError(
                    f"{name}: expected {n} joint limits (one per body), got shape {arr.shape}"
                )
            if np.any(np.isnan(arr)):
                raise InvalidInputError(f"{name}: expected numbers or +-inf, got NaN")
        if np.any(lo == np.inf) or np.any(hi == -np.inf):
            raise InvalidInputError(
                "lower/upper: a lower limit of +inf or an upper limit of -inf leaves no "
                "admissible angle"
            )
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(
                f"lower[{i}] > upper[{i}]: expected lower <= upper, got {lo[i]} > {hi[i]}"
            )
        return lo, hi

    def _point_mass(self, i: int, pm) -> PointMass:
        if not isinstance(pm, PointMass):
            try:
                body, point, mass = pm
            except (TypeError, ValueError) as e:
                raise InvalidInputError(
                    f"point_masses[{i}]: expected PointMass or (body, (x, y), mass), got {pm!r}"
                ) from e
            pm = PointMass(body, tuple(point), mass)
        body = self.body_index(pm.body, f"point_masses[{i}].body")
        point = check_finite_vector(f"point_masses[{i}].point", pm.point, 2)
        mass = check_positive(f"point_masses[{i}].mass", pm.mass, allow_zero=True)
        return PointMass(body, (float(point[0]), float(point[1])), mass)

    def check_posture(self, q, name: str = "q", *, within_limits: bool = False) -> np.ndarray:
        """Return ``q`` as a finite ``(n,)`` array; optionally require it inside the limits."""
        arr = check_finite_vector(name, q, self.n)
        if within_limits:
            bad = np.flatnonzero((arr < self.lower) | (arr > self.upper))
            if bad.size:
                i = int(bad[0])
                raise InvalidInputError(
                    f"{name}[{i}]: expected a posture inside the joint limits "
                    f"[{self.lower[i]}, {self.upper[i]}], got {arr[i]}"
                )
        return arr

    def body_index(self, body: int, name: str = "body") -> int:
        """Normalise a body index (negative counts from the end) or raise."""
        if isinstance(body, bool) or not isinstance(body, (int, np.integer)):
            raise InvalidInputError(f"{name}: expected a body index, got {body!r}")
        b = int(body) + (self.n if body < 0 else 0)
        if not 0 <= b < self.n:
            raise InvalidInputError(
                f"{name}: expected an index in [-{self.n}, {self.n}), got {body}"
            )
        return b

    # ------------------------------------------------------------------ kinematics
    def frames(self, q) -> Frames:
        """Forward kinematics of posture ``q``; O(n) for a chain, one matmul for a tree.

        No validation (the hot path): callers pass a checked ``(n,)`` float posture.
        """
        return Frames(self, np.asarray(q, dtype=float))

    def com(self, q) -> np.ndarray:
        """Total centre of mass ``G(q)``, shape (2,) [length]."""
        return self.frames(self.check_posture(q)).com

    def com_jacobian(self, q) -> np.ndarray:
        """Kinetic (CoM) Jacobian ``J_G(q)`` of paper eq. (7), shape (2, n) [length/rad]."""
        return kinetic_jacobian(self.frames(self.check_posture(q)))

    def effector(self, q, body: int = -1, point=None) -> np.ndarray:
        """Position of a point fixed on ``body`` (default: the tip of the last body)."""
        b = self.body_index(body)
        return effector_point(
            self, self.frames(self.check_posture(q)), b, self.effector_local(b, point)
        )

    def effector_jacobian(self, q, body: int = -1, point=None) -> np.ndarray:
        """Position Jacobian of an effector point, shape (2, n) [length/rad]."""
        b = self.body_index(body)
        fr = self.frames(self.check_posture(q))
        return effector_jacobian(self, fr, b, self.effector_local(b, point))

    def orientation(self, q, body: int = -1) -> float:
        """Absolute angle of ``body`` [rad]."""
        return float(self.frames(self.check_posture(q)).phi[self.body_index(body)])

    def orientation_jacobian(self, q=None, body: int = -1) -> np.ndarray:
        """Jacobian of the absolute angle of ``body``: ones on its ancestors and itself, (1, n)."""
        return self.ancestors[self.body_index(body)][None, :].copy()

    def effector_local(self, body: int, point=None) -> np.ndarray:
        """Effector point in the body frame: ``point`` or the body's tip ``(L, 0)``."""
        if point is None:
            return np.array([self.lengths[body], 0.0])
        return check_finite_vector("point", point, 2)

    def augmented_bodies(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Masses ``m_aj`` (n,) and centres of mass ``G_aj`` (n, 2) of the augmented bodies.

        The augmented body of joint ``j`` is body ``j`` with everything it carries (paper
        section 3). Bodies of zero augmented mass get ``G_aj = O_j``.
        """
        fr = self.frames(self.check_posture(q))
        body_g = fr.origins + _rotate(fr.cos, fr.sin, self.body_com)
        moments = self.ancestors.T @ (self.body_mass[:, None] * body_g)
        ma = self.augmented_mass
        with np.errstate(invalid="ignore", divide="ignore"):
            ga = np.where(ma[:, None] > 0, moments / ma[:, None], fr.origins)
        return ma.copy(), ga

    def body_coms(self, q) -> np.ndarray:
        """World centre of mass of each body's own segment mass, shape (n, 2)."""
        fr = self.frames(self.check_posture(q))
        return fr.origins + _rotate(fr.cos, fr.sin, self.coms)

    def tips(self, q) -> np.ndarray:
        """World position of each body's tip ``(L_i, 0)``, shape (n, 2) (for drawing)."""
        fr = self.frames(self.check_posture(q))
        return fr.origins + np.column_stack((self.lengths * fr.cos, self.lengths * fr.sin))

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """Return the posture ``q`` itself, as a copy (a planar figure's chart is the identity)."""
        return np.array(q, dtype=float)

    def clip(self, q) -> np.ndarray:
        """Project ``q`` on the joint-limit box."""
        return np.clip(q, self.lower, self.upper)

    def limit_state(self, q, atol: float = 1e-12) -> np.ndarray:
        """Per joint: -1 at its lower limit, +1 at its upper limit, 0 inside (within atol)."""
        q = np.asarray(q, dtype=float)
        state = np.zeros(self.n, dtype=int)
        state[q <= self.lower + atol] = -1
        state[q >= self.upper - atol] = 1
        return state

    @property
    def reach(self) -> float:
        """Upper bound on the distance from the base to any point of the figure."""
        norms = np.linalg.norm(self.offsets, axis=1)
        tip_len = np.maximum(self.lengths, np.linalg.norm(self.body_com, axis=1))
        return float((self.ancestors @ norms + tip_len).max())

    def __repr__(self) -> str:
        """Kind, size and mass."""
        kind = "chain" if self.is_chain else "tree"
        return f"<{type(self).__name__} {kind} n={self.n} mass={self.total_mass:g}>"


KinematicModel = PlanarTree | RobotModel
"""A figure the driver steps: a planar tree or a spatial (Pinocchio) model."""

KinematicFrames = Frames | RobotFrames
"""The kinematics of one posture of a :data:`KinematicModel` (``model.frames(q)``)."""


def check_model(model: object) -> KinematicModel:
    """Return ``model`` if it is a :class:`PlanarTree` or a spatial :class:`RobotModel`.

    Raises
    ------
    InvalidInputError
        Anything else; a scenario passed in its place is told to pass ``scenario.model``.
    """
    if not isinstance(model, (PlanarTree, RobotModel)):
        raise InvalidInputError(
            f"model: expected a PlanarTree, PlanarChain or RobotModel, got {type(model).__name__}"
            + (" (pass scenario.model)" if hasattr(model, "model") else "")
        )
    return model


class PlanarChain(PlanarTree):
    """A serial planar chain: body ``i`` carried by body ``i - 1``.

    Parameters
    ----------
    lengths, masses : sequence of float, length n
        Segment lengths and masses; each segment is a uniform rod by default (its centre
        of mass at its midpoint).
    lower, upper : sequence of float, length n
        Joint limits [rad]; ``+-inf`` allowed.
    tip_mass : float, optional
        A point mass at the tip of the last segment (the paper's 3-dof arm).
    **kwargs
        Any further :class:`PlanarTree` keyword (``coms``, ``point_masses``, ``base``, ...).
    """

    def __init__(self, lengths, masses, lower, upper, tip_mass: float = 0.0, **kwargs):
        lengths_arr = check_finite_vector("lengths", lengths)
        n = lengths_arr.shape[0]
        if n == 0:
            raise InvalidInputError("lengths: expected at least one segment, got none")
        tip = check_positive("tip_mass", tip_mass, allow_zero=True)
        pms = list(kwargs.pop("point_masses", ()))
        if tip > 0:
            pms.append(PointMass(n - 1, (float(lengths_arr[-1]), 0.0), tip))
        super().__init__(
            np.arange(n) - 1, lengths_arr, masses, lower, upper, point_masses=pms, **kwargs
        )
        self.tip_mass = tip
