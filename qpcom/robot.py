"""Spatial figures from Pinocchio: :class:`RobotModel` and its :class:`RobotFrames`.

A :class:`RobotModel` wraps a ``pinocchio.Model`` (built from a URDF or handed over)
so that every method of qpcom drives it through the one step driver, exactly as a
:class:`~qpcom.model.PlanarTree`.

Coordinates
-----------
A configuration ``q`` lives on the model's manifold (``nq`` numbers: a free-flyer base
carries a unit quaternion). qpcom's methods work on the ``nv`` coordinates of a chart of
that manifold,

    q(x) = integrate(q_a, x),     x(q) = difference(q_a, q),

around an anchor configuration ``q_a``: the zero of every joint whose configuration is a
vector space (revolute, prismatic: ``nq_j = nv_j``, so ``x_j = q_j`` exactly and the joint
box is the URDF's), and the pose given at construction (``anchor``) for the others (a
free-flyer base, spherical joints). The chart covers every configuration whose base
rotation differs from the anchor's by less than π. A step ``Δx`` of a method is
integrated by Pinocchio: ``q⁺ = integrate(q_a, x + Δx)``. Only one-dimensional joints
with finite limits are in the box; the other coordinates are unbounded.

Task Jacobians are taken in the chart: ``∂(·)/∂x = J(q) · dIntegrate(q_a, x)`` where
``J(q)`` is Pinocchio's Jacobian on the tangent space at ``q``; the second factor is the
identity except on the blocks of non-vector-space joints (a free flyer's is
``Jexp6(x_base)``). Where Pinocchio's ``Jexp6`` and ``Jlog6`` (the pose error's
Jacobian) are inaccurate, rotations from 1e-4 to 5e-3 rad, their series are summed
instead (:data:`ROUGH_ANGLE`).

Second derivatives (the curvature terms ``Σ_d r_d ∂²x_d/∂x∂x`` the second-order finish
uses) are analytic in the joints: with ``(v_k, ω_k)`` the world twist of coordinate ``k``
(Pinocchio's ``data.J``), a point ``p`` moved by coordinates ``l`` upstream of ``k`` has
``∂J_p,k/∂q_l = ω_l × J_p,k`` (``k`` upstream of ``l``: ``ω_k × J_p,l``), so the CoM's
is one product of the angular Jacobian with ``J_G × r``; a ``LOCAL`` frame Jacobian's
column ``k`` changes only with the coordinates ``l`` downstream of it (between its joint
and the frame), by ``ad(J_k) J_l``. Two
six-dimensional factors have no derivative in Pinocchio and are differentiated by
Richardson-extrapolated central differences (:data:`TANGENT_STEP`; no kinematics, about
1e-13): the pose error's ``Jlog6(X) Ad(X⁻¹)`` along the six twists of ``X``, and the
chart's ``dIntegrate`` on the blocks of the non-vector-space joints.

Pinocchio is the optional extra ``robots`` (``pip install "qpcom[robots]"``); it is
imported when a :class:`RobotModel` is first built.
"""

from __future__ import annotations

import copy
import functools
import math
import os
import warnings
import xml.etree.ElementTree as ElementTree
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from qpcom.errors import (
    InvalidInputError,
    OptionalDependencyError,
    QpcomWarning,
    UnknownNameError,
)
from qpcom.validation import as_float_array

if TYPE_CHECKING:
    import pinocchio

__all__ = ["RobotModel", "RobotFrames", "load_pinocchio"]

LIMIT_INFINITY = 1e300
"""A URDF or Pinocchio position limit at or beyond this magnitude means "no limit"."""
QUATERNION_ATOL = 1e-9
"""How far from unit norm a configuration's quaternions may be before it is refused."""
REANCHOR_ANGLE = 0.5 * np.pi
"""A solve whose start is turned farther than this from the anchor [rad] re-anchors."""
TANGENT_STEP = 1e-2
"""Step ``h`` of the differences of the six-dimensional factors (second derivatives).

``f'(0) ≈ [32 D(h) - 5 D(2h) + D(4h)/8] / (45 h)``, ``D(s) = f(s) - f(-s)``: the sixth-order
Richardson extrapolation of central differences, truncation ``~h⁶ |f⁽⁷⁾|`` and rounding
``~ε/h`` (its accuracy: docs/spatial.md, "Second derivatives")."""
ROUGH_ANGLE = 5e-3
"""Pinocchio 4.1's ``Jlog6`` and ``Jexp6`` lose accuracy to cancellation at rotation
angles from about 1e-4 rad up to this [rad] (docs/spatial.md measures how much): there
qpcom sums their series (:func:`_jlog6`, :func:`_jexp6`), and the differences' perturbed
rotations stay out of that range (:func:`_clear_step`)."""
CONSTANT_SUBSPACE_JOINTS = frozenset(
    "JointModel" + k
    for k in (
        "RX", "RY", "RZ", "RevoluteUnaligned", "RUBX", "RUBY", "RUBZ",
        "RevoluteUnboundedUnaligned", "PX", "PY", "PZ", "PrismaticUnaligned", "HX", "HY", "HZ",
        "HelicalUnaligned", "Translation", "Planar", "Spherical", "FreeFlyer",
    )
)  # fmt: skip
"""Pinocchio joints whose motion subspace is constant in the joint's frame (the one-axis
joints) or whose ``integrate`` is the exponential of their subgroup (planar, spherical,
free flyer): a world Jacobian column then changes by ``∂J_k/∂q_l = ad(J_l) J_k``, which the
analytic second derivatives rest on. Models with others (``SphericalZYX``, ``Universal``,
``Ellipsoid``, composite or mimic joints) have none: the curvatures are ``None``."""
_RICHARDSON = ((1.0, 32.0 / 45.0), (2.0, -5.0 / 45.0), (4.0, 1.0 / 360.0))
"""``(s / h, weight · h)`` of :data:`TANGENT_STEP`'s extrapolation, on ``f(s) - f(-s)``."""


def _clear_step(angle: float, cut: float = np.inf) -> float:
    """Return the differences' step ``h`` for a rotation of ``angle`` [rad] from the identity.

    A perturbation by ``s`` about an axis gives a rotation between ``|angle - s|`` and
    ``angle + s``; with ``s`` in ``{h, 2h, 4h}`` all of them stay above
    :data:`ROUGH_ANGLE` (or the perturbed angle below ``angle``): ``h`` is
    :data:`TANGENT_STEP`, raised past ``angle + ROUGH_ANGLE`` for small angles and
    lowered to ``(angle - ROUGH_ANGLE) / 4`` between; and below ``(cut - angle) / 5``
    (``log6``'s cut at π: no perturbed rotation may cross it).
    """
    if angle <= 3.0 * ROUGH_ANGLE:
        h = max(TANGENT_STEP, angle + ROUGH_ANGLE)
    else:
        h = min(TANGENT_STEP, (angle - ROUGH_ANGLE) / 4.0)
    return min(h, max((cut - angle) / 5.0, 1e-6))


TAYLOR_ANGLE = 1e-4
"""Below this rotation angle [rad] Pinocchio's ``Jlog6`` and ``Jexp6`` take their Taylor
branch (exact to round-off); from it up to :data:`ROUGH_ANGLE` qpcom sums their series."""
_JLOG6_SERIES = (1.0, 0.5, 1.0 / 12.0, 0.0, -1.0 / 720.0, 0.0, 1.0 / 30240.0, 0.0, -1.0 / 1209600.0)
"""``Jlog6(exp ξ) = Σ_n c_n ad(ξ)ⁿ`` (``B_n (-1)ⁿ / n!``); the next term is below 1e-27
per metre of translation for rotations under :data:`ROUGH_ANGLE` (``ad(ξ)ⁿ`` holds the
translation once at most: ``|ad(ξ)ⁿ| ≲ n θⁿ⁻¹ |ρ|``)."""
_JEXP6_SERIES = tuple((-1.0) ** n / float(np.prod(np.arange(1, n + 2))) for n in range(9))
"""``Jexp6(ξ) = Σ_n (-1)ⁿ ad(ξ)ⁿ / (n + 1)!`` (next term below 1e-24 per metre there)."""


def _rough(xi: np.ndarray) -> bool:
    """Whether Pinocchio's ``Jlog6`` / ``Jexp6`` are inaccurate at twist ``xi`` (6,).

    That is, whether its rotation angle ``|xi[3:]|`` is in ``[TAYLOR_ANGLE, ROUGH_ANGLE)``.
    """
    a2 = float(xi[3] * xi[3] + xi[4] * xi[4] + xi[5] * xi[5])
    return TAYLOR_ANGLE * TAYLOR_ANGLE <= a2 < ROUGH_ANGLE * ROUGH_ANGLE


SERIES_DROP = 1e-17
"""A term ``c_n ad(ξ)ⁿ`` of :func:`_twist_series` bounded below this is left out (the series'
leading term is the identity: this is below its rounding)."""


def _twist_series(coefficients: tuple[float, ...], xi: np.ndarray) -> np.ndarray:
    """Return ``Σ_n c_n ad(ξ)ⁿ`` (6, 6) for a twist ``ξ`` (6,), linear part first (Horner).

    ``ad(ξ) = [[ŵ, ρ̂], [0, ŵ]]`` (``ξ = (ρ, w)``) has ``|ad(ξ)ⁿ| ≤ n θⁿ⁻¹ (θ + |ρ|)``
    (``θ = |w|``); the trailing terms bounded below :data:`SERIES_DROP` are not summed.
    """
    x0, x1, x2, w0, w1, w2 = xi.tolist()
    A = np.array(
        (
            (0.0, -w2, w1, 0.0, -x2, x1),
            (w2, 0.0, -w0, x2, 0.0, -x0),
            (-w1, w0, 0.0, -x1, x0, 0.0),
            (0.0, 0.0, 0.0, 0.0, -w2, w1),
            (0.0, 0.0, 0.0, w2, 0.0, -w0),
            (0.0, 0.0, 0.0, -w1, w0, 0.0),
        )
    )
    theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    size = theta + math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    last = len(coefficients) - 1
    while last > 1 and abs(coefficients[last]) * last * theta ** (last - 1) * size < SERIES_DROP:
        last -= 1
    out = A * coefficients[last]
    out.flat[::7] += coefficients[last - 1]
    for n in range(last - 2, -1, -1):
        out = out.dot(A)
        out.flat[::7] += coefficients[n]
    return out


def _jlog6(pin: Any, X: Any, xi: np.ndarray) -> np.ndarray:
    """Return ``Jlog6(X)`` (6, 6), ``xi = log6(X)``: Pinocchio's, or its series where rough."""
    if _rough(xi):
        return _twist_series(_JLOG6_SERIES, xi)
    return np.asarray(pin.Jlog6(X), dtype=float)


def _jexp6(pin: Any, v: np.ndarray) -> np.ndarray:
    """Return ``Jexp6(v)`` (6, 6): Pinocchio's, or its series where rough (:func:`_rough`)."""
    if _rough(v):
        return _twist_series(_JEXP6_SERIES, v)
    return np.asarray(pin.Jexp6(v), dtype=float)


def load_pinocchio() -> Any:
    """Import and return :mod:`pinocchio`, or raise :class:`OptionalDependencyError`."""
    try:
        import pinocchio
    except ImportError as e:
        raise OptionalDependencyError(
            "pinocchio is needed for spatial models: pip install 'qpcom[robots]' "
            "(the PyPI package is named 'pin')"
        ) from e
    return pinocchio


class RobotModel:
    """A spatial articulated figure: a Pinocchio model, its data and qpcom's chart.

    Parameters
    ----------
    model : pinocchio.Model
        The kinematic and inertial model (copied: later edits of the caller's model do
        not reach this one).
    anchor : (nq,) array-like, optional
        Configuration whose non-vector-space joints (free-flyer base, spherical joints)
        anchor the chart (see the module docstring); default the neutral configuration.
        Pass the figure's reference posture for a free-flyer whose base may turn.
    name : str, optional
        A name for reports (default the model's).

    Attributes
    ----------
    model : pinocchio.Model
    data : pinocchio.Data
        Scratch data of the algorithms (one per model; :class:`RobotFrames` know when
        it holds their posture).
    nq, nv, n : int
        Configuration size, tangent size, and ``n = nv`` (the size of a step).
    lower, upper : (nv,) float
        The box of the chart coordinates [rad or m]; ``±inf`` where unbounded.
    names : tuple of str
        One name per chart coordinate: the joint's name for a one-dimensional joint,
        ``"<joint>:<k>"`` for coordinate ``k`` of a larger one.
    total_mass : float
        [kg]
    analytic_curvature : bool
        Whether every joint is one of :data:`CONSTANT_SUBSPACE_JOINTS` (the tasks'
        second derivatives exist; else they are ``None``).
    """

    def __init__(self, model: pinocchio.Model, *, anchor: Any = None, name: str | None = None):
        pin = load_pinocchio()
        if not isinstance(model, pin.Model):
            raise InvalidInputError(
                f"model: expected a pinocchio.Model, got {type(model).__name__}"
            )
        mimic = [
            model.names[j]
            for j in range(1, model.njoints)
            if "Mimic" in model.joints[j].shortname()
        ]
        if mimic:
            raise InvalidInputError(
                f"model: expected joints without mimic coupling, got mimic joints "
                f"{', '.join(mimic)} (build the model without mimic=True: each is then an "
                "independent joint, or lock it)"
            )
        self._pin = pin
        self.model = pin.Model(model)
        self.data = self.model.createData()
        self.name = str(name) if name is not None else str(self.model.name)
        m = self.model
        self.nq, self.nv = int(m.nq), int(m.nv)
        self.n = self.nv
        if self.nv == 0:
            raise InvalidInputError("model: expected at least one degree of freedom, got none")
        lower = np.full(self.nv, -np.inf)
        upper = np.full(self.nv, np.inf)
        names: list[str] = []
        vector_space = np.zeros(self.nv, dtype=bool)
        lo_q = np.asarray(m.lowerPositionLimit, dtype=float)
        hi_q = np.asarray(m.upperPositionLimit, dtype=float)
        for j in range(1, m.njoints):
            jm = m.joints[j]
            iq, iv, nqj, nvj = jm.idx_q, jm.idx_v, jm.nq, jm.nv
            if nvj == 1:
                names.append(m.names[j])
            else:
                names.extend(f"{m.names[j]}:{k}" for k in range(nvj))
            if nqj == nvj:
                vector_space[iv : iv + nvj] = True
                lo, hi = lo_q[iq : iq + nqj], hi_q[iq : iq + nqj]
                if np.isnan(lo).any() or np.isnan(hi).any():
                    raise InvalidInputError(f"model: joint {m.names[j]!r} has a NaN position limit")
                lower[iv : iv + nvj] = np.where(np.abs(lo) < LIMIT_INFINITY, lo, -np.inf)
                upper[iv : iv + nvj] = np.where(np.abs(hi) < LIMIT_INFINITY, hi, np.inf)
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(
                f"model: joint {names[i]!r} has lower limit {lower[i]} above its upper limit "
                f"{upper[i]}"
            )
        self.lower, self.upper = lower, upper
        self.names = tuple(names)
        self._identity_chart = bool(vector_space.all())
        # The chart's Jacobian differs from the identity on the blocks of these joints.
        self._curved_blocks = [
            (m.joints[j].idx_v, m.joints[j].idx_v + m.joints[j].nv)
            for j in range(1, m.njoints)
            if m.joints[j].nq != m.joints[j].nv
        ]
        # upstream[l, k]: coordinate l belongs to a joint supporting coordinate k's joint
        # (its own included); same_joint[l, k]: both of one joint. The second derivatives'
        # sparsity (RobotFrames.com_curvature).
        upstream = np.zeros((self.nv, self.nv), dtype=bool)
        same_joint = np.zeros((self.nv, self.nv), dtype=bool)
        for j in range(1, m.njoints):
            own = slice(m.joints[j].idx_v, m.joints[j].idx_v + m.joints[j].nv)
            same_joint[own, own] = True
            k = j
            while k > 0:
                upstream[m.joints[k].idx_v : m.joints[k].idx_v + m.joints[k].nv, own] = True
                k = int(m.parents[k])
        self._upstream, self._same_joint = upstream, same_joint
        self._below = upstream & ~same_joint  # l strictly upstream of k
        self.analytic_curvature = all(
            m.joints[j].shortname() in CONSTANT_SUBSPACE_JOINTS for j in range(1, m.njoints)
        )
        self._curved_kinds = [
            m.joints[j].shortname() for j in range(1, m.njoints) if m.joints[j].nq != m.joints[j].nv
        ]
        # The rotation coordinates of the chart's curved joints (its edge is a turn of π).
        self._rotations: list[slice] = []
        for j in range(1, m.njoints):
            jm, kind = m.joints[j], m.joints[j].shortname()
            if "FreeFlyer" in kind:
                self._rotations.append(slice(jm.idx_v + 3, jm.idx_v + 6))
            elif "Spherical" in kind and jm.nq != jm.nv:
                self._rotations.append(slice(jm.idx_v, jm.idx_v + 3))
            elif "Planar" in kind:
                self._rotations.append(slice(jm.idx_v + 2, jm.idx_v + 3))
        a = np.asarray(pin.neutral(m), dtype=float)
        if anchor is not None:
            given = self._check_configuration(anchor, "anchor")
            for j in range(1, m.njoints):
                jm = m.joints[j]
                if jm.nq != jm.nv:
                    a[jm.idx_q : jm.idx_q + jm.nq] = given[jm.idx_q : jm.idx_q + jm.nq]
        self.anchor = a
        self.total_mass = float(pin.computeTotalMass(m))
        if not self.total_mass > 0:
            raise InvalidInputError(f"model: expected a positive total mass, got {self.total_mass}")
        self._holder: RobotFrames | None = None  # whose posture ``data`` holds
        self._level = 0  # 1: placements of the joints, 2: and the joint Jacobians
        self._supports: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame_support
        self._frame_ids: dict[str, int] = {}  # the frames asked for, whose Jacobians
        # every RobotFrames computes together (tasks ask for theirs at validation)
        self.reach = self._reach()

    def __getstate__(self) -> dict:
        """Pickle the model without its scratch data and the Pinocchio module."""
        state = dict(self.__dict__)
        for key in ("_pin", "data", "_holder"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        """Rebuild the scratch data on unpickling."""
        self.__dict__.update(state)
        self._pin = load_pinocchio()
        self.data = self.model.createData()
        self._holder, self._level = None, 0

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str,
        floating_base: bool = False,
        *,
        locked_joints: Sequence[str] = (),
        reference: Any = None,
        anchor: Any = None,
        name: str | None = None,
    ) -> RobotModel:
        """Build a model from a URDF file.

        Parameters
        ----------
        path : str
            The URDF file (meshes are not read: only kinematics and inertias).
        floating_base : bool
            Give the model a free-flyer root joint (a standing figure's base).
        locked_joints : sequence of str
            Joints to lock at their value in ``reference`` (a reduced model).
        reference : (nq,) array-like, optional
            Configuration of the full model where locked joints are locked (default
            neutral).
        anchor, name
            As for :class:`RobotModel`; ``anchor`` is a configuration of the reduced model.

        Raises
        ------
        InvalidInputError
            The file does not exist or cannot be parsed; an unknown joint to lock.

        Warns
        -----
        QpcomWarning
            The URDF has ``<mimic>`` joints not locked: each becomes an independent joint
            (Pinocchio's default reading); lock them to keep them fixed.
        """
        pin = load_pinocchio()
        _check_urdf_file(path)
        mimic = sorted(set(_mimic_joints(path)) - set(locked_joints))
        if mimic:
            warnings.warn(
                f"path: the URDF's mimic joints {', '.join(mimic)} are read as independent "
                "joints (qpcom has no mimic coupling); pass them in locked_joints to keep "
                "them fixed",
                QpcomWarning,
                stacklevel=2,
            )
        try:
            if floating_base:
                model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            else:
                model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError, OSError) as e:
            raise InvalidInputError(f"path: could not read a URDF from {str(path)!r}: {e}") from e
        if locked_joints:
            model = _reduced(pin, model, locked_joints, reference)
        elif reference is not None:
            raise InvalidInputError(
                "reference: only used with locked_joints (the configuration they are locked "
                "at), got a reference and no joint to lock"
            )
        return cls(model, anchor=anchor, name=name)

    @classmethod
    def from_pinocchio(cls, model: pinocchio.Model, **kwargs: Any) -> RobotModel:
        """Wrap an existing ``pinocchio.Model`` (copied); keywords as :class:`RobotModel`."""
        return cls(model, **kwargs)

    def _reach(self) -> float:
        """Return a length scale of the figure [m]: the largest distance between joint origins."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, self.anchor_configuration())
        pts = np.array([np.asarray(M.translation) for M in self.data.oMi[1:]])
        self._holder = None
        span = float(np.ptp(pts, axis=0).max()) if pts.shape[0] > 1 else 0.0
        return max(span, 1e-3)

    # ------------------------------------------------------------------ coordinates
    def anchor_configuration(self) -> np.ndarray:
        """Return the configuration of chart coordinates ``x = 0`` (nq,)."""
        return self.anchor.copy()

    def _check_configuration(self, q: Any, name: str) -> np.ndarray:
        arr = as_float_array(name, q, "a configuration vector")
        if arr.ndim != 1 or arr.shape[0] != self.nq:
            raise InvalidInputError(
                f"{name}: expected a configuration of shape ({self.nq},), got shape {arr.shape}"
            )
        _check_finite(arr, name)
        if not self._pin.isNormalized(self.model, arr, QUATERNION_ATOL):
            raise InvalidInputError(
                f"{name}: expected unit quaternions in the configuration (within "
                f"{QUATERNION_ATOL:g}); normalise it with pinocchio.normalize"
            )
        return arr

    def chart(self, q: Any, name: str = "q") -> np.ndarray:
        """Chart coordinates ``x = difference(q_a, q)`` (nv,) of a configuration (nq,)."""
        arr = self._check_configuration(q, name)
        if self._identity_chart:
            return arr
        return np.asarray(self._pin.difference(self.model, self.anchor, arr), dtype=float)

    def turn_from_anchor(self, q: Any, name: str = "q") -> float:
        """Largest rotation [rad] of a free flyer, spherical or planar joint from the anchor's.

        The chart ends at π; :func:`qpcom.solve` re-anchors (:meth:`reanchored`) a start
        turned by more than :data:`REANCHOR_ANGLE`.
        """
        x = self.check_posture(q, name)
        return max((float(np.linalg.norm(x[r])) for r in self._rotations), default=0.0)

    def reanchored(self, q: Any) -> RobotModel:
        """Return this figure with its chart anchored at configuration ``q``'s curved joints.

        The same ``pinocchio.Model`` (shared, never modified) with its own data; the
        vector-space joints keep their coordinates (``x_j = q_j``), so the box, the names
        and every configuration's kinematics are unchanged.
        """
        q = self.configuration(self.check_posture(q))
        view = copy.copy(self)
        a = self.anchor.copy()
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq != jm.nv:
                a[jm.idx_q : jm.idx_q + jm.nq] = q[jm.idx_q : jm.idx_q + jm.nq]
        view.anchor = a
        view.data = self.model.createData()
        view._holder, view._level = None, 0
        view._frame_ids = dict(self._frame_ids)
        return view

    def configuration(self, x: np.ndarray) -> np.ndarray:
        """Return the configuration ``q = integrate(q_a, x)`` (nq,) of chart coordinates (nv,)."""
        x = np.asarray(x, dtype=float)
        if self._identity_chart:
            return x.copy()
        return np.asarray(self._pin.integrate(self.model, self.anchor, x), dtype=float)

    def check_posture(self, q: Any, name: str = "q", *, within_limits: bool = False) -> np.ndarray:
        """Return the chart coordinates (nv,) of a configuration (nq,) or of coordinates (nv,).

        Both are accepted: where ``nq == nv`` the two coincide (the chart of vector-space
        joints is the identity), elsewhere their sizes tell them apart.

        Raises
        ------
        InvalidInputError
            Wrong size, non-finite values, non-unit quaternions, or (``within_limits``) a
            coordinate outside the joint box, naming the joint.
        """
        arr = as_float_array(name, q, "a configuration vector")
        if self.nv != self.nq and not (arr.ndim == 1 and arr.shape[0] in (self.nq, self.nv)):
            raise InvalidInputError(
                f"{name}: expected a configuration of shape ({self.nq},) or chart coordinates "
                f"of shape ({self.nv},), got shape {arr.shape}"
            )
        if arr.ndim == 1 and arr.shape[0] == self.nv and self.nv != self.nq:
            x = _check_finite(arr, name)
        else:
            x = self.chart(arr, name)
        if within_limits:
            out = np.flatnonzero((x < self.lower) | (x > self.upper))
            if out.size:
                i = int(out[0])
                raise InvalidInputError(
                    f"{name}: joint {self.names[i]!r} at {x[i]} is outside its limits "
                    f"[{self.lower[i]}, {self.upper[i]}]"
                )
        return x

    def clip(self, q: Any) -> np.ndarray:
        """Project chart coordinates (or a configuration) on the joint box (nv,)."""
        return np.clip(self.check_posture(q), self.lower, self.upper)

    def limit_state(self, q: Any, atol: float = 1e-12) -> np.ndarray:
        """Per chart coordinate: -1 at its lower limit, +1 at its upper limit, else 0."""
        x = self.check_posture(q)
        state = np.zeros(self.nv, dtype=int)
        state[x <= self.lower + atol] = -1
        state[x >= self.upper - atol] = 1
        return state

    # ------------------------------------------------------------------ frames
    def frame_id(self, frame: str) -> int:
        """Index of the frame named ``frame`` (raises :class:`UnknownNameError`)."""
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not isinstance(frame, str) or not self.model.existFrame(frame):
                known = [f.name for f in self.model.frames]
                raise UnknownNameError("frame", frame, known)
            fid = int(self.model.getFrameId(frame))
            self._frame_ids[frame] = fid
        return fid

    def frame_support(self, fid: int) -> tuple[np.ndarray, np.ndarray]:
        """Return the coordinates moving frame ``fid`` (k,) and ``below`` on them (k, k), 0 or 1.

        The coordinates of the joints supporting the frame's joint (root first): its
        Jacobian's only nonzero columns; ``below[i, j]``: coordinate ``i`` strictly upstream
        of coordinate ``j``.
        """
        got = self._supports.get(fid)
        if got is None:
            m = self.model
            joints = list(m.supports[m.frames[fid].parentJoint])[1:]
            idx = [
                v
                for j in joints
                for v in range(m.joints[j].idx_v, m.joints[j].idx_v + m.joints[j].nv)
            ]
            sup = np.array(idx, dtype=int)
            got = (sup, self._below[np.ix_(sup, sup)].astype(float))
            self._supports[fid] = got
        return got

    def frames(self, q: np.ndarray) -> RobotFrames:
        """Kinematics at chart coordinates ``q`` (nv,), computed as they are asked for.

        No validation (the hot path): callers pass checked chart coordinates. ``q`` is
        copied (later edits of the caller's array do not reach the frames).
        """
        return RobotFrames(self, np.array(q, dtype=float))

    def com(self, q: Any) -> np.ndarray:
        """Total centre of mass (3,) [m] in the world frame."""
        return self.frames(self.check_posture(q)).com.copy()

    def _is_configuration(self, q: Any) -> bool:
        """Whether ``q`` is a configuration (nq,) rather than chart coordinates (nv,)."""
        return self.nq != self.nv and np.shape(q) == (self.nq,)

    def _chart_blocks(self, x: np.ndarray) -> list[np.ndarray]:
        """Return ``dIntegrate(q_a, x)`` on each curved block [a, b) (the chart's Jacobian).

        A free flyer's block is ``Jexp6(x[a:b])``, summed as a series where Pinocchio's
        is rough (:func:`_rough`: up to 3e-6 off at 2e-4 rad with 0.4 m of translation).
        """
        pin = self._pin
        blocks: list[np.ndarray] = []
        T = None
        for (a, b), kind in zip(self._curved_blocks, self._curved_kinds):
            if "FreeFlyer" in kind:
                blocks.append(_jexp6(pin, x[a:b]))
                continue
            if T is None:
                T = np.asarray(
                    pin.dIntegrate(self.model, self.anchor, x, pin.ArgumentPosition.ARG1)
                )
                T = T.reshape(self.nv, self.nv)
            blocks.append(T[a:b, a:b].copy())
        return blocks

    def _tangent(self, J: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Turn a chart Jacobian (m, nv) at ``x`` into Pinocchio's tangent one at ``q(x)``.

        ``J_x = J_v dIntegrate(q_a, x)``: the curved blocks are solved back.
        """
        if not self._curved_blocks:
            return J
        J = J.copy()
        for (a, b), T in zip(self._curved_blocks, self._chart_blocks(x)):
            J[:, a:b] = np.linalg.solve(T.T, J[:, a:b].T).T
        return J

    def com_jacobian(self, q: Any) -> np.ndarray:
        """CoM Jacobian (3, nv) [m per unit] (the kinetic Jacobian of paper eq. 7).

        The derivative with respect to what ``q`` is: for a configuration (nq,),
        Pinocchio's Jacobian on the tangent space at ``q`` (``jacobianCenterOfMass``;
        a free-flyer's twist in its own frame); for chart coordinates (nv,), the
        derivative with respect to them (what the methods use). Where ``nq == nv`` the
        two are the same.
        """
        x = self.check_posture(q)
        J = self.frames(x).com_jacobian.copy()
        return self._tangent(J, x) if self._is_configuration(q) else J

    def frame_pose(self, q: Any, frame: str) -> np.ndarray:
        """Placement of ``frame`` in the world, a 4×4 homogeneous matrix [m]."""
        return self.frames(self.check_posture(q)).placement(self.frame_id(frame)).homogeneous.copy()

    def frame_jacobian(self, q: Any, frame: str, reference: str = "local") -> np.ndarray:
        """Frame Jacobian (6, nv), linear rows first.

        ``reference`` is ``"local"`` (twist in the frame) or ``"world-aligned"`` (the
        frame's origin, world axes: Pinocchio's ``LOCAL_WORLD_ALIGNED``). With respect to
        what ``q`` is, as :meth:`com_jacobian`: Pinocchio's tangent Jacobian
        (``computeFrameJacobian``) for a configuration, the chart's for chart
        coordinates.
        """
        x = self.check_posture(q)
        J = self.frames(x).frame_jacobian(self.frame_id(frame), reference).copy()
        return self._tangent(J, x) if self._is_configuration(q) else J

    def __repr__(self) -> str:
        """Name, sizes and mass."""
        return (
            f"<RobotModel {self.name} nq={self.nq} nv={self.nv} "
            f"bounded={int(np.isfinite(self.lower).sum())} mass={self.total_mass:g}>"
        )


def _check_finite(arr: np.ndarray, name: str) -> np.ndarray:
    """Return ``arr``, or raise :class:`InvalidInputError` naming its non-finite entries."""
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidInputError(f"{name}: expected finite values, got NaN or inf at {bad}")
    return arr


def _mimic_joints(path: Any) -> list[str]:
    """Names of the moving joints of the URDF at ``path`` that carry a ``<mimic>`` element."""
    try:
        root = ElementTree.parse(str(path)).getroot()
    except (ElementTree.ParseError, OSError):
        return []  # (Pinocchio's parser reports what is wrong with the file)
    return [
        str(j.get("name"))
        for j in root.iter("joint")
        if j.find("mimic") is not None and j.get("type") != "fixed"
    ]


def _check_urdf_file(path: Any) -> None:
    """Refuse a path that is no readable URDF file before Pinocchio's parser prints to stderr."""
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"path: expected a URDF file path, got {type(path).__name__}")
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(f"path: expected a URDF file, got the directory {str(p)!r}")
    if not p.is_file():
        raise InvalidInputError(f"path: expected a URDF file, got {str(p)!r} (no such file)")
    try:
        head = p.read_text(encoding="utf-8", errors="replace")[:65536]
    except OSError as e:
        raise InvalidInputError(f"path: could not read {str(p)!r}: {e}") from e
    if "<robot" not in head:
        raise InvalidInputError(f"path: expected a URDF (a <robot> element), got {str(p)!r}")


def _reduced(pin: Any, model: Any, locked: Sequence[str], reference: Any) -> Any:
    """Return the model with the joints ``locked`` fixed at their value in ``reference``."""
    if isinstance(locked, str) or not all(isinstance(n, str) for n in locked):
        raise InvalidInputError(f"locked_joints: expected a list of joint names, got {locked!r}")
    if len(set(locked)) != len(locked):
        raise InvalidInputError(f"locked_joints: expected distinct joint names, got {list(locked)}")
    ids = []
    for name in locked:
        if not model.existJointName(name) or name == "universe":
            known = [model.names[j] for j in range(1, model.njoints)]
            raise UnknownNameError("locked_joints", name, known)
        ids.append(int(model.getJointId(name)))
    if len(ids) == model.njoints - 1:
        raise InvalidInputError(
            "locked_joints: expected to leave at least one joint free, got every joint locked"
        )
    q = pin.neutral(model) if reference is None else as_float_array("reference", reference)
    if q.shape != (model.nq,):
        raise InvalidInputError(
            f"reference: expected a configuration of shape ({model.nq},), got {q.shape}"
        )
    if not np.all(np.isfinite(q)) or not pin.isNormalized(model, q, QUATERNION_ATOL):
        raise InvalidInputError(
            f"reference: expected a finite configuration with unit quaternions, got {q.tolist()}"
        )
    return pin.buildReducedModel(model, ids, q)


_SKEW3 = np.zeros((3, 3, 3))
for _c, (_i, _j) in enumerate(((1, 2), (2, 0), (0, 1))):
    _SKEW3[_c, _j, _i], _SKEW3[_c, _i, _j] = 1.0, -1.0
_BRACKET6 = np.zeros((6, 6, 6))
_BRACKET6[:3, :3, 3:] = _BRACKET6[:3, 3:, :3] = -_SKEW3
_BRACKET6[3:, 3:, 3:] = -_SKEW3
_SKEW = _SKEW3.reshape(3, 9)
"""``[v]× = (v @ _SKEW).reshape(3, 3)`` (``[v]× u = v × u``)."""
_BRACKET = _BRACKET6.reshape(6, 36)
"""``ρ · ad(a) b = aᵀ Q b`` with ``Q = (ρ @ _BRACKET).reshape(6, 6)``, twists linear first."""


@functools.lru_cache(maxsize=16)
def _stencil(n: int, affine: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the steps (K, n) and weights (n, K) of a derivative by differences.

    ``Σ_k weights[i, k] f(x + steps[k]) ≈ ∂f/∂x_i``: the extrapolation of
    :data:`_RICHARDSON` with step ``h``, except along the first ``affine`` coordinates,
    where ``f`` is affine and one central difference of unit step is exact.
    """
    steps, weights = [], []
    for i in range(n):
        pairs = ((1.0, 0.5),) if i < affine else _RICHARDSON
        hi = 1.0 if i < affine else h
        for scale, w in pairs:
            for sign in (1.0, -1.0):
                step = np.zeros(n)
                step[i] = sign * scale * hi
                steps.append(step)
                weights.append((i, sign * w / hi))
    W = np.zeros((n, len(steps)))
    for k, (i, w) in enumerate(weights):
        W[i, k] = w
    return np.array(steps), W


def _block_chart(
    pin: Any, robot: RobotModel, kind: str, a: int, b: int, x: np.ndarray
) -> tuple[Any, int, float]:
    """Return ``s ↦ dIntegrate(q_a, x + s)[a:b, a:b]`` on block ``[a, b)``, and its stencil.

    The stencil: how many leading coordinates the block is affine in (a free flyer's
    translation: ``Jexp6`` is affine in it) and the step (:func:`_clear_step` of the
    block's rotation from the anchor).
    """
    if "FreeFlyer" in kind:
        base = x[a:b].copy()
        angle = float(np.linalg.norm(base[3:]))
        return (lambda s: np.asarray(pin.Jexp6(base + s))), 3, _clear_step(angle)
    arg = pin.ArgumentPosition.ARG1

    def block(s: np.ndarray) -> np.ndarray:
        z = x.copy()
        z[a:b] += s
        T = np.asarray(pin.dIntegrate(robot.model, robot.anchor, z, arg))
        return T.reshape(robot.nv, robot.nv)[a:b, a:b]

    angle = float(np.linalg.norm(x[a : a + 3])) if "Spherical" in kind else 0.0
    return block, 0, _clear_step(angle)


@functools.lru_cache(maxsize=16)
def _twist_stencil(pin: Any, h: float) -> tuple[list, np.ndarray, np.ndarray]:
    """Return the left translations of :meth:`RobotFrames.pose_curvature`'s differences.

    ``steps``: the ``pinocchio.SE3`` ``E_k = exp(s_k)`` of :func:`_stencil`'s steps
    (step ``h``) over the six twist coordinates (``F`` is affine along the three
    translations: the rotation stays, ``log6``'s linear part is affine in the
    translation); ``adjoints`` (6 K, 6): the ``Ad(E_k⁻¹)`` stacked (``Ad((E X)⁻¹) =
    Ad(X⁻¹) Ad(E⁻¹)``);
    ``weights`` (6, K): ``Σ_k weights[b, k] f(E_k X) ≈ ∂f(exp(t e_b) X)/∂t``.
    """
    twists, weights = _stencil(6, 3, h)
    steps = [pin.exp6(pin.Motion(t)) for t in twists]
    adjoints = np.array([np.asarray(E.inverse().action, dtype=float) for E in steps])
    return steps, adjoints.reshape(-1, 6), weights


REFERENCES = {"local": "LOCAL", "world-aligned": "LOCAL_WORLD_ALIGNED"}
"""The reference frames a frame Jacobian may be expressed in, by qpcom's name."""


class RobotFrames:
    """Kinematics of one posture of a :class:`RobotModel`, computed when first asked for.

    The model's one ``data`` is shared: a :class:`RobotFrames` recomputes what it needs
    when another posture was evaluated since, and keeps copies of what it has read. The
    first Jacobian asked for computes them all at once: the CoM's and the ``LOCAL`` one
    of every frame the model was asked about (:meth:`RobotModel.frame_id`) and the world
    angular rows, one pass of Pinocchio's ``computeJointJacobians``. The tasks' second
    derivatives (:meth:`com_curvature`, :meth:`point_curvature`, :meth:`pose_curvature`)
    are built from these (see the module docstring).

    Attributes
    ----------
    q : (nv,) chart coordinates.
    configuration : (nq,) the configuration on the manifold.
    com : (3,) total centre of mass [m].
    com_jacobian : (3, nv) CoM Jacobian in chart coordinates.
    world_angular : (3, nv) angular velocity of each chart coordinate's bodies [rad/unit].
    """

    __slots__ = (
        "robot",
        "q",
        "configuration",
        "_com",
        "_jcom",
        "_poses",
        "_local",
        "_relative_poses",
        "_chart",
        "_omega",
        "_slopes",
    )

    def __init__(self, robot: RobotModel, q: np.ndarray):
        self.robot = robot
        self.q = q
        self.configuration = robot.configuration(q)
        self._com: np.ndarray | None = None
        self._jcom: np.ndarray | None = None
        self._poses: dict[int, Any] = {}
        self._local: dict[int, np.ndarray] = {}
        self._relative_poses: dict[tuple[int, bytes], list[Any]] = {}
        self._chart: list[np.ndarray] | None = None  # dIntegrate's curved blocks
        self._omega: np.ndarray | None = None  # (3, nv) world angular Jacobian, chart
        self._slopes: list[tuple[np.ndarray, np.ndarray]] | None = None  # (T⁻ᵀ, ∂T/∂x)

    def _sync(self, level: int) -> Any:
        """Make the model's data hold this posture up to ``level``; return the data."""
        r = self.robot
        if r._holder is not self:
            r._holder, r._level = self, 0
        if r._level < level:
            pin = r._pin
            if level == 1:
                pin.forwardKinematics(r.model, r.data, self.configuration)
            else:
                pin.computeJointJacobians(r.model, r.data, self.configuration)
            r._level = level
        return r.data

    def _jacobians(self, extra: int | None = None) -> None:
        """Compute the CoM Jacobian (and the world angular rows) and the known frames' ``LOCAL`` ones."""
        r = self.robot
        pin, m = r._pin, r.model
        data = self._sync(2)
        fids = [f for f in r._frame_ids.values() if f not in self._local]
        if extra is not None and extra not in fids and extra not in self._local:
            fids.append(extra)
        blocks = []
        if self._jcom is None:
            # the world angular rows (second derivatives), read before the CoM's pass
            blocks.append(np.array(data.J, dtype=float).reshape(6, m.nv)[3:])
            jcom = pin.jacobianCenterOfMass(m, data, False)  # (3,) when nv == 1
            blocks.append(np.asarray(jcom, dtype=float).reshape(3, m.nv))
            if self._com is None:
                self._com = np.array(data.com[0], dtype=float)
        for fid in fids:
            M = pin.updateFramePlacement(m, data, fid)
            if fid not in self._poses:
                self._poses[fid] = pin.SE3(M)
            Jf = pin.getFrameJacobian(m, data, fid, pin.LOCAL)
            blocks.append(np.asarray(Jf, dtype=float).reshape(6, m.nv))
        if not blocks:
            return
        J = np.vstack(blocks) if len(blocks) > 1 else blocks[0]
        if r._curved_blocks:
            J = J.copy() if len(blocks) == 1 else J  # (a frame's block is Pinocchio's)
            for (a, b), T in zip(r._curved_blocks, self._chart_blocks()):
                J[:, a:b] = J[:, a:b] @ T
        i = 0
        if self._jcom is None:
            self._omega, self._jcom, i = J[:3], J[3:6], 6
        for fid in fids:
            self._local[fid] = J[i : i + 6]
            i += 6

    @property
    def com(self) -> np.ndarray:
        """(3,) total centre of mass [m]."""
        if self._com is None:
            r = self.robot
            data = self._sync(1)
            r._pin.centerOfMass(r.model, data, r._pin.KinematicLevel.POSITION, False)
            self._com = np.array(data.com[0], dtype=float)
        return self._com

    @property
    def com_jacobian(self) -> np.ndarray:
        """(3, nv) CoM Jacobian in chart coordinates [m per chart unit]."""
        if self._jcom is None:
            self._jacobians()
        return cast(np.ndarray, self._jcom)

    def placement(self, fid: int) -> Any:
        """World placement of frame ``fid`` (a ``pinocchio.SE3``, a copy)."""
        M = self._poses.get(fid)
        if M is None:
            r = self.robot
            data = self._sync(1)
            M = r._pin.SE3(r._pin.updateFramePlacement(r.model, data, fid))
            self._poses[fid] = M
        return M

    def frame_jacobian(self, fid: int, reference: str = "local") -> np.ndarray:
        """Jacobian (6, nv) of frame ``fid`` in chart coordinates, linear rows first.

        ``"local"``: the frame's twist in its own axes; ``"world-aligned"``: the
        velocity of its origin and its angular velocity in world axes,
        ``diag(R, R) J_local`` (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
        """
        if reference not in REFERENCES:
            raise UnknownNameError("reference", reference, tuple(REFERENCES))
        J = self._local.get(fid)
        if J is None:
            self._jacobians(fid)
            J = self._local[fid]
        if reference == "local":
            return J
        R = np.asarray(self.placement(fid).rotation)
        return np.vstack((R @ J[:3], R @ J[3:]))

    def _log(self, fid: int, target: np.ndarray) -> list[Any]:
        """Return ``[X, log6(X), F]`` for ``X = M⁻¹ M*``, ``F`` None until :meth:`_relative`.

        Kept per frame and target: the error, the Jacobian and the curvature of a pose
        task read them at one posture; a merit evaluation reads the error only.
        """
        key = (fid, target.tobytes())
        rel = self._relative_poses.get(key)
        if rel is None:
            pin = self.robot._pin
            X = self.placement(fid).actInv(pin.SE3(target))
            rel = [X, np.array(pin.log6(X).vector, dtype=float), None]
            self._relative_poses[key] = rel
        return rel

    def _relative(self, fid: int, target: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray]:
        """Return ``X = M⁻¹ M*`` (``pinocchio.SE3``), ``log6(X)`` (6,) and ``F`` (6, 6).

        ``F = Jlog6(X) Ad(X⁻¹)``, computed on first use (:meth:`_log`).
        """
        rel = self._log(fid, target)
        X, xi, F = rel
        if F is None:
            F = rel[2] = _jlog6(self.robot._pin, X, xi) @ np.asarray(X.inverse().action)
        return X, xi, F

    def pose_error(self, fid: int, target: np.ndarray) -> np.ndarray:
        """Return ``log6(M⁻¹ M*)`` (6,) [m, rad], linear part first, ``M`` frame ``fid``'s pose.

        ``target`` is the 4×4 homogeneous matrix of ``M*``.
        """
        return cast(np.ndarray, self._log(fid, target)[1]).copy()

    def pose_jacobian(self, fid: int, target: np.ndarray) -> np.ndarray:
        """Return ``-∂ log6(M⁻¹ M*)/∂x = Jlog6(X) Ad(X⁻¹) J_local`` (6, nv), ``X = M⁻¹ M*``."""
        return self._relative(fid, target)[2] @ self.frame_jacobian(fid, "local")

    # -------------------------------------------------------------- second derivatives
    def _chart_blocks(self) -> list[np.ndarray]:
        """Return ``dIntegrate(q_a, x)`` on each curved block (the chart's Jacobian there)."""
        if self._chart is None:
            self._chart = self.robot._chart_blocks(self.q)
        return self._chart

    def _chart_slopes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Return, per curved block ``[a, b)`` with chart block ``T``: ``(T⁻ᵀ, D)``.

        ``D[k] = ∂T/∂x_{a+k}`` (n, n, n): differences (:func:`_block_chart`) of the
        block's ``dIntegrate`` along its own coordinates (``Jexp6`` for a free flyer;
        a one-coordinate block, a continuous joint, has ``T = 1``); the chart's Jacobian
        is constant elsewhere.
        """
        if self._slopes is None:
            r = self.robot
            pin = r._pin
            slopes = []
            for (a, b), kind, T in zip(r._curved_blocks, r._curved_kinds, self._chart_blocks()):
                n = b - a
                D = np.zeros((n, n, n))  # a continuous joint's T = 1
                if n > 1:
                    block, affine, h = _block_chart(pin, r, kind, a, b, self.q)
                    steps, weights = _stencil(n, affine, h)
                    values = np.array([block(step) for step in steps])
                    if "FreeFlyer" in kind and _rough(self.q[a:b]):
                        # the translated points keep the rough rotation (the turned ones
                        # are clear of it): Jexp6's series there
                        for k in range(2 * affine):
                            values[k] = _jexp6(pin, self.q[a:b] + steps[k])
                    values = values.reshape(len(steps), -1)
                    D = (weights @ values).reshape(n, n, n)
                slopes.append((np.linalg.inv(T).T, D))
            self._slopes = slopes
        return self._slopes

    def _with_chart_term(self, H: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        """Add the chart's own curvature to ``H`` (n, n) and return its symmetric part.

        ``H`` is ``Tᵀ (∂J/∂q) T`` (the task's tangent-space Jacobian ``J`` differentiated
        along the chart's Jacobian ``T``); the second derivative in the chart adds
        ``Σ_a g_a ∂T_a·/∂x`` with ``g = J_tangentᵀ r`` (``gradient`` is ``Tᵀ g``, the
        chart's ``(J T)ᵀ r``), only on the curved blocks.
        """
        r = self.robot
        for (a, b), (T_inv_t, D) in zip(r._curved_blocks, self._chart_slopes()):
            H[a:b, a:b] += (T_inv_t @ gradient[a:b] @ D).T
        return 0.5 * (H + H.T)

    @property
    def world_angular(self) -> np.ndarray:
        """(3, nv) angular rows of the world Jacobian in chart coordinates [rad per unit].

        Column ``k``: the angular velocity ``ω_k`` of the bodies coordinate ``k`` moves
        (zero where a coordinate is translational).
        """
        if self._omega is None:
            self._jacobians()  # computes it with the CoM Jacobian
        return cast(np.ndarray, self._omega)

    def _point_curvature(self, omega: np.ndarray, Jp: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Return ``Σ_d w_d ∂²p_d/∂x∂x`` (n, n) of a point with chart Jacobian ``Jp`` (3, n).

        ``∂J_p,k/∂q_l = ω_l × J_p,k`` for ``l`` upstream of ``k`` (its own joint included)
        and ``ω_k × J_p,l`` for ``k`` strictly upstream of ``l``: with
        ``A[l, k] = ω_l · (J_p,k × w)`` and ``C = A`` on the upstream pairs (zero
        elsewhere), ``H = C + Cᵀ - A ∘ same_joint``. ``omega`` (3, n) are the
        coordinates' angular velocities (world axes); ``Jp`` may be a mass-weighted sum of
        points (the CoM: summed over a subtree, the same ``ω_l × J_p,k`` holds).
        """
        r = self.robot
        A = (omega.T @ (w @ _SKEW).reshape(3, 3).T) @ Jp  # A[l, k] = ω_l · (J_p,k × w)
        C = np.where(r._upstream, A, 0.0)
        H = C + C.T - np.where(r._same_joint, A, 0.0)
        return self._with_chart_term(H, Jp.T @ w)

    def com_curvature(self, w: np.ndarray) -> np.ndarray | None:
        """Return ``Σ_d w_d ∂²G_d/∂x∂x`` (nv, nv) [m per chart unit²], ``w`` (3,) on x, y, z.

        Analytic (:meth:`_point_curvature` on the CoM Jacobian: ``J_G,k`` is the velocity
        of coordinate ``k``'s subtree CoM times its mass share, so the bodies' sum is one
        product), plus the chart's term; symmetric. ``None`` without
        :attr:`RobotModel.analytic_curvature`.
        """
        if not self.robot.analytic_curvature:
            return None
        return self._point_curvature(self.world_angular, self.com_jacobian, w)

    def point_curvature(self, fid: int, w: np.ndarray) -> np.ndarray | None:
        """Return ``Σ_d w_d ∂²p_d/∂x∂x`` (nv, nv) for frame ``fid``'s origin ``p``, ``w`` (3,).

        World axes (the rows of the ``"world-aligned"`` Jacobian); analytic as
        :meth:`com_curvature` (``None`` where that is).
        """
        if not self.robot.analytic_curvature:
            return None
        J = self.frame_jacobian(fid, "world-aligned")
        return self._point_curvature(J[3:], J[:3], w)

    def pose_curvature(self, fid: int, target: np.ndarray, w: np.ndarray) -> np.ndarray | None:
        """Return ``Σ_d w_d ∂J_d/∂x`` (nv, nv) of ``J = F(X) J_local`` (:meth:`pose_jacobian`).

        ``X = M⁻¹ M*``, ``F = Jlog6(X) Ad(X⁻¹)``; ``w`` (6,) weighs the rows of ``J`` (the
        curvature of ``-w · log6(X)``). Moving coordinate ``l`` turns ``X`` by
        ``exp(-t J_local,l)`` on the left, so

            H = -J_localᵀ Pᵀ J_local + Σ_{k strictly upstream of l} ρ · ad(J_local,k) J_local,l,

        with ``P[b] = wᵀ ∂F(exp(t e_b) X)/∂t`` (differences along the six twists ``e_b``,
        step :func:`_clear_step` of ``X``'s angle) and ``ρ = Fᵀ w`` (a ``LOCAL``
        Jacobian's column ``k`` changes only with the coordinates ``l`` downstream of it,
        by ``ad(J_k) J_l``); plus the chart's term; symmetric. ``None`` without
        :attr:`RobotModel.analytic_curvature`.
        """
        if not self.robot.analytic_curvature:
            return None
        pin = self.robot._pin
        X, xi, F = self._relative(fid, target)
        ad_inv = np.asarray(X.inverse().action)
        h = _clear_step(float(np.linalg.norm(xi[3:])), cut=np.pi)
        steps, adjoints, weights = _twist_stencil(pin, h)
        logs = np.array([pin.Jlog6(E * X) for E in steps])  # (K, 6, 6)
        if _rough(xi):  # the translations keep X's rotation
            for k in range(6):
                Y = steps[k] * X
                logs[k] = _jlog6(pin, Y, pin.log6(Y).vector)
        # P[b] = Σ_k weights[b, k] wᵀ Jlog6(E_k X) Ad(X⁻¹) Ad(E_k⁻¹)
        V = (w @ logs) @ ad_inv  # (K, 6)
        P = (weights[:, :, None] * V).reshape(6, -1) @ adjoints
        J = self.frame_jacobian(fid, "local")
        rho = F.T @ w
        Q = (rho @ _BRACKET).reshape(6, 6)  # ρ · ad(J_k) J_l = J_kᵀ Q J_l
        sup, below = self.robot.frame_support(fid)  # J's nonzero columns
        Js = J[:, sup]
        H = np.zeros((self.robot.nv, self.robot.nv))
        H[np.ix_(sup, sup)] = below * (Js.T @ (Q @ Js)) - Js.T @ (P.T @ Js)
        return self._with_chart_term(H, J.T @ rho)

    def __repr__(self) -> str:
        """Short description with the CoM."""
        return f"<RobotFrames nv={self.q.shape[0]} com={self.com.tolist()}>"
