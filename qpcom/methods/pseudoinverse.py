"""Damped least-squares pseudo-inverse, Inverse Kinetics (eq. 8) and cascaded control.

``J⁺`` is the damped least-squares pseudo-inverse ``V diag(σ / (σ² + λ²)) Uᵀ`` of
``J = U Σ Vᵀ``; with ``λ = 0`` it is the Moore-Penrose pseudo-inverse with singular
values at or below ``rank_tol · σ_max`` treated as zero. Projectors on null spaces are
always exact (undamped, rank-revealing SVD): ``P = I - V_r V_rᵀ``.

Two cascades for a stack of levels ``(J_k, Δx_k)``, then an optional joint-space ``Δz``:

* printed (paper eqs. 9/10, nested): ``Δθ = J₁⁺Δx₁ + P₁(J₂⁺Δx₂ + P₂(… + P_K Δz))``;
* optimal (Siciliano-Slotine / Nakamura): ``Δθ₁ = J₁⁺Δx₁``,
  ``Δθ_k = Δθ_{k-1} + (J_k P_{1..k-1})⁺ (Δx_k - J_k Δθ_{k-1})``, then
  ``+ P_{1..K} (Δz - Δθ_K)`` with ``P_{1..k}`` the projector on the null space of
  ``[J₁; …; J_k]`` (``= P_{1..K} Δz`` in exact arithmetic: ``Δθ_K`` is orthogonal to that
  null space). A lower level never changes what a higher level achieves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.validation import as_float_array, check_positive

__all__ = [
    "DEFAULT_RANK_TOL",
    "dls_pinv",
    "null_basis",
    "chain_last",
    "chain_level",
    "chain_scale",
    "null_step",
    "nullspace_projector",
    "inverse_kinetics",
    "cascade_printed",
    "cascade_optimal",
    "cascade",
    "CASCADES",
    "dls_solve_2row",
    "dls_dual_2row",
]

DEFAULT_RANK_TOL = 1e-12
CASCADES = ("optimal", "printed")


def _rank(s: np.ndarray, rank_tol: float) -> int:
    if s.size == 0 or s[0] <= 0.0:
        return 0
    return int(np.count_nonzero(s > rank_tol * s[0]))


def _pinv(J: np.ndarray, damping: float, rank_tol: float) -> np.ndarray:
    """:func:`dls_pinv` without the input checks (the methods' inner loops)."""
    m, n = J.shape
    if m == 0 or n == 0:
        return np.zeros((n, m))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    r = _rank(s, rank_tol)
    f = np.zeros_like(s)
    sr = s[:r]
    f[:r] = sr / (sr * sr + damping * damping) if damping > 0 else 1.0 / sr
    return (Vt.T * f) @ U.T


def dls_pinv(J: np.ndarray, damping: float = 0.0, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """Damped least-squares pseudo-inverse ``V diag(σ/(σ² + λ²)) Uᵀ`` of ``J``.

    Parameters
    ----------
    J : (m, n) array
        The matrix, finite.
    damping : float
        λ >= 0, in the units of ``J``; 0 gives the Moore-Penrose pseudo-inverse.
    rank_tol : float
        Relative threshold (of ``σ_max``) at or below which singular values count as zero.

    Returns
    -------
    (n, m) array

    Raises
    ------
    InvalidInputError
        ``J`` not a finite 2-D array, ``damping < 0`` or ``rank_tol <= 0``.
    """
    A = as_float_array("J", J, "a 2-D matrix of numbers")
    if A.ndim != 2:
        raise InvalidInputError(f"J: expected a 2-D matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise InvalidInputError("J: expected finite values, got NaN or inf")
    return _pinv(
        A, check_positive("damping", damping, allow_zero=True), check_positive("rank_tol", rank_tol)
    )


def dls_dual_2row(
    J: np.ndarray,
    dx: np.ndarray,
    damping: float = 0.0,
    rank_tol: float = DEFAULT_RANK_TOL,
    scale: float = 0.0,
) -> tuple[float, float, float, float]:
    """Dual coefficients of the damped pseudo-inverse of a two-row ``J``: ``J⁺ dx = Jᵀ y``.

    ``y = Σ_i u_i (u_iᵀ dx) / (σ_i² + λ²)`` over the singular values
    ``σ_i > rank_tol · max(σ₁, scale)`` of ``J`` (2, n), and ``z`` the same sum over the
    dropped ones (0 where ``λ = 0``): ``y + z = (J Jᵀ + λ² I)⁻¹ dx``, the scaled residual
    ``(dx - J J⁺ dx) / λ²`` of the damped step. The singular values and left singular
    vectors are those of the 2x2 Gram matrix ``G = J Jᵀ = [[a, b], [b, c]]``:
    ``σ₁² = (a + c)/2 + √(((a - c)/2)² + b²)``, ``σ₂² = det G / σ₁²`` and
    ``u₁ = (cos t, sin t)`` with ``t = ½ atan2(2b, a - c)``. ``det G = ac - b²`` cancels
    when the rows are nearly parallel; there it is recomputed as ``a |J₁ - (b/a) J₀|²``
    (one Gram-Schmidt step), accurate to rounding of ``J`` itself, so the rank decision
    is the SVD's.

    Parameters
    ----------
    J : (2, n) Jacobian [task units / rad]; dx : (2,) target [task units].
    damping : λ >= 0; rank_tol : relative rank threshold.
    scale : singular values are kept above ``rank_tol · max(σ₁, scale)`` (a chain's scale,
        :func:`chain_level`; 0: relative to ``σ₁``).

    Returns
    -------
    (y0, y1, z0, z1) [1 / task units].
    """
    # ndarray.dot is matmul's BLAS call (the same numbers) with less per-call overhead.
    (a, b), (_, c) = J.dot(J.T).tolist()
    lam2 = damping * damping
    d0, d1 = dx.tolist() if isinstance(dx, np.ndarray) else (float(dx[0]), float(dx[1]))
    tr = a + c
    if not tr > 0.0:
        return (0.0, 0.0, d0 / lam2, d1 / lam2) if lam2 > 0.0 else (0.0, 0.0, 0.0, 0.0)
    half = 0.5 * (a - c)
    rad = math.hypot(half, b)
    s1sq = 0.5 * tr + rad
    det = a * c - b * b
    if det <= 1e-3 * a * c:
        if a >= c:
            w = J[1] - (b / a) * J[0]
            det = a * float(w.dot(w))
        else:
            w = J[0] - (b / c) * J[1]
            det = c * float(w.dot(w))
    s2sq = max(det, 0.0) / s1sq
    t = 0.5 * math.atan2(b, half)  # u₁ = (cos t, sin t)
    cos_t, sin_t = math.cos(t), math.sin(t)
    p1 = (cos_t * d0 + sin_t * d1) / (s1sq + lam2)
    y0, y1 = p1 * cos_t, p1 * sin_t
    s1 = math.sqrt(s1sq)
    floor = rank_tol * max(s1, scale)
    if math.sqrt(s2sq) > floor:
        p2 = (-sin_t * d0 + cos_t * d1) / (s2sq + lam2)
        return y0 - p2 * sin_t, y1 + p2 * cos_t, 0.0, 0.0
    p2 = (-sin_t * d0 + cos_t * d1) / (s2sq + lam2) if lam2 > 0.0 else 0.0
    if s1 > floor:
        return y0, y1, -p2 * sin_t, p2 * cos_t
    # (only with a chain's scale: the level is rounding against it, no direction kept)
    if lam2 > 0.0:
        return 0.0, 0.0, y0 - p2 * sin_t, y1 + p2 * cos_t
    return 0.0, 0.0, 0.0, 0.0


def dls_solve_2row(
    J: np.ndarray,
    dx: np.ndarray,
    damping: float = 0.0,
    rank_tol: float = DEFAULT_RANK_TOL,
    scale: float = 0.0,
) -> np.ndarray:
    """``dls_pinv(J, damping, rank_tol) @ dx`` for a two-row ``J`` (2, n), in closed form.

    ``J⁺ dx = Jᵀ y`` with the kept dual coefficients ``y`` of :func:`dls_dual_2row`, the SVD
    formula of :func:`dls_pinv` term by term (with ``scale > σ₁`` the singular values
    kept are those above ``rank_tol · scale``: a chain's level, :func:`chain_level`).
    Zero columns of ``J`` give exactly zero steps (how CIC drops a joint).

    Parameters
    ----------
    J : (2, n) Jacobian [task units / rad]; dx : (2,) target [task units].
    damping : λ >= 0; rank_tol : relative rank threshold; scale : as for
        :func:`dls_dual_2row`.

    Returns
    -------
    (n,) step [rad].
    """
    y0, y1, _, _ = dls_dual_2row(J, dx, damping, rank_tol, scale)
    return np.array((y0, y1)).dot(J)


def null_basis(J: np.ndarray, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """Orthonormal basis (n, n - rank) of the null space of ``J`` (m, n)."""
    return null_step(J, 0.0, rank_tol)[0]


def chain_scale(scale: float, J: np.ndarray) -> float:
    """Return the scale of a null-space chain with level ``J`` (m, n) added (:func:`chain_level`).

    ``max(scale, |J|_F / √min(m, n))``: a lower bound of ``σ_max(J)``, so that the rounding
    a large level leaves in ``J Z`` (about ``ε |J|``) never counts as rank; at the first
    level it is below ``σ_max(J_1)``, which the level's SVD then sets.

    Raises
    ------
    InvalidInputError
        ``J`` has a NaN or an infinite entry (the SVD the chain takes next may then
        never return).
    """
    m, n = J.shape
    if not (m and n):
        return scale
    sq = float(np.vdot(J, J))
    if not math.isfinite(sq):  # (LAPACK's SVD of a matrix with inf may never return)
        raise InvalidInputError(
            "J: expected finite values, got NaN or inf (or entries whose squares overflow)"
        )
    return max(scale, math.sqrt(sq / min(m, n)))


def _kept(s: np.ndarray, scale: float, rank_tol: float) -> tuple[int, float]:
    """``(rank, scale)`` of a chain level with singular values ``s`` (see :func:`chain_level`)."""
    scale = max(scale, float(s[0])) if s.size else scale
    return (int(np.count_nonzero(s > rank_tol * scale)) if scale > 0.0 else 0), scale


def _chain_step(
    U: np.ndarray, s: np.ndarray, Vt: np.ndarray, r: np.ndarray, damping: float, kept: int
) -> np.ndarray:
    """``Σ_{i < kept} v_i σ_i / (σ_i² + λ²) u_iᵀ r`` (``1 / σ_i`` undamped)."""
    sr = s[:kept]
    f = sr / (sr * sr + damping * damping) if damping > 0 else 1.0 / sr
    return cast(np.ndarray, Vt[:kept].T.dot(f * U[:, :kept].T.dot(r)))


def null_step(JZ: np.ndarray, scale: float, rank_tol: float) -> tuple[np.ndarray, float]:
    """``(N, scale)`` of :func:`chain_level` without the level's solve."""
    m, p = JZ.shape
    if m == 0:
        return np.eye(p), scale
    _, s, Vt = np.linalg.svd(JZ, full_matrices=True)
    kept, scale = _kept(s, scale, rank_tol)
    return Vt[kept:].T, scale


def chain_level(
    JZ: np.ndarray, r: np.ndarray, damping: float, scale: float, rank_tol: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """One level of a null-space chain from one SVD of ``J_k Z`` (m, p): its step and ``N``.

    With ``Z`` (n, p) an orthonormal basis of the null space of the levels above, that of
    ``[J_1; …; J_k]`` is spanned by ``Z N``, ``N`` (p, p - rank) the null basis of
    ``J_k Z``. The rank counts the singular values above ``rank_tol · scale``, ``scale``
    the chain's: ``σ_max(J_1)`` at the first level, then the largest of the scale so far,
    ``σ_max(J_k Z)`` and :func:`chain_scale`'s bound of ``σ_max(J_k)`` (which the caller
    adds before the call). A level that the levels above span to rounding adds no rank
    and no step: the step ``y = (J_k Z)⁺_λ r`` (p,) keeps the same singular values.

    Parameters
    ----------
    JZ : (m, p) the level's Jacobian on the null space left by the levels above.
    r : (m,) the level's target less what the levels above achieve [task units].
    damping : λ >= 0; scale : the chain's scale with this level's bound added
        (:func:`chain_scale`; at the first level ``chain_scale(0, J_1) <= σ_max(J_1)``);
        rank_tol : relative rank threshold.

    Returns
    -------
    (y, N, scale)
    """
    m, p = JZ.shape
    if m == 0:
        return np.zeros(p), np.eye(p), scale
    U, s, Vt = np.linalg.svd(JZ, full_matrices=True)
    kept, scale = _kept(s, scale, rank_tol)
    return _chain_step(U, s, Vt, r, damping, kept), Vt[kept:].T, scale


def chain_last(
    JZ: np.ndarray, r: np.ndarray, damping: float, scale: float, rank_tol: float
) -> np.ndarray:
    """Return the step of a chain's last level (no basis below it), :func:`chain_level`'s ``y``.

    A two-row level in closed form (:func:`dls_solve_2row` with the chain's scale).
    """
    m, p = JZ.shape
    if m == 2:
        return dls_solve_2row(JZ, r, damping, rank_tol, scale)
    if m == 0 or p == 0:
        return np.zeros(p)
    U, s, Vt = np.linalg.svd(JZ, full_matrices=False)
    kept, _ = _kept(s, scale, rank_tol)
    return _chain_step(U, s, Vt, r, damping, kept)


def nullspace_projector(J: np.ndarray, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """Orthogonal projector ``I - J⁺J`` (n, n) on the null space of ``J``."""
    Z = null_basis(J, rank_tol)
    return Z @ Z.T


def inverse_kinetics(
    J: np.ndarray,
    dx: np.ndarray,
    dz: np.ndarray | None = None,
    damping: float = 0.0,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> np.ndarray:
    """Paper eq. (8): ``Δθ = J⁺Δx + (I - J⁺J)Δz`` (the projector undamped)."""
    dq = _pinv(J, damping, rank_tol) @ dx
    if dz is not None:
        dq = dq + nullspace_projector(J, rank_tol) @ dz
    return dq


def cascade_printed(
    jacobians: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    dz: np.ndarray | None = None,
    damping: float = 0.0,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> np.ndarray:
    """Paper eqs. (9)/(10), nested for any number of levels, first = highest priority."""
    n = jacobians[0].shape[1]
    inner = np.zeros(n) if dz is None else np.asarray(dz, dtype=float)
    for J, dx in zip(reversed(jacobians), reversed(targets)):
        inner = _pinv(J, damping, rank_tol) @ dx + nullspace_projector(J, rank_tol) @ inner
    return inner


def cascade_optimal(
    jacobians: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    dz: np.ndarray | None = None,
    damping: float = 0.0,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> np.ndarray:
    """Optimal cascade for any number of levels (null-space basis form).

    Level ``k`` solves ``min |J_k Z y - (Δx_k - J_k Δθ)|² + λ²|y|²`` with ``Z`` an
    orthonormal basis of the null space of the levels above; this equals
    ``(J_k P)⁺ (Δx_k - J_k Δθ)`` with ``P = Z Zᵀ``. One SVD per level gives its
    pseudo-inverse and the next basis (:func:`chain_level`); a last two-row level takes
    the closed form :func:`dls_solve_2row`.
    """
    n = jacobians[0].shape[1]
    dq = np.zeros(n)
    Z: np.ndarray | None = None  # None: the identity
    scale = 0.0
    last = len(jacobians) - 1
    for k, (J, dx) in enumerate(zip(jacobians, targets)):
        JZ = J if Z is None else J.dot(Z)
        r = dx - J.dot(dq) if k else np.asarray(dx, dtype=float)
        scale = chain_scale(scale, J)
        if k < last or dz is not None:
            y, N, scale = chain_level(JZ, r, damping, scale, rank_tol)
        else:
            y = chain_last(JZ, r, damping, scale, rank_tol)
        dq = dq + (y if Z is None else Z.dot(y))
        if k == last and dz is None:
            return dq
        Z = N if Z is None else Z.dot(N)
        if Z.shape[1] == 0:
            return dq
    if Z is not None:  # the posture term dz in the last null space
        dq = dq + Z.dot(Z.T.dot(np.asarray(dz, dtype=float) - dq))
    return dq


def cascade(
    kind: str,
    jacobians: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    dz: np.ndarray | None,
    damping: float,
    rank_tol: float,
) -> np.ndarray:
    """Dispatch to :func:`cascade_optimal` or :func:`cascade_printed` by name."""
    if len(jacobians) == 1:
        return inverse_kinetics(jacobians[0], targets[0], dz, damping, rank_tol)
    if kind == "optimal":
        return cascade_optimal(jacobians, targets, dz, damping, rank_tol)
    return cascade_printed(jacobians, targets, dz, damping, rank_tol)
