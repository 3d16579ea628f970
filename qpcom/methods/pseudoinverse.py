"""Damped least-squares pseudo-inverse, Inverse Kinetics (eq. 8) and cascaded control.

``J⁺`` is the damped least-squares pseudo-inverse ``V diag(σ / (σ² + λ²)) Uᵀ`` of
``J = U Σ Vᵀ``; with ``λ = 0`` it is the Moore-Penrose pseudo-inverse with singular
values at or below ``rank_tol · σ_max`` treated as zero. Projectors on null spaces are
always exact (undamped, rank-revealing SVD): ``P = I - V_r V_rᵀ``.

Two cascades for a stack of levels ``(J_k, Δx_k)``, then an optional joint-space ``Δz``:

* printed (paper eqs. 9/10, nested): ``Δθ = J₁⁺Δx₁ + P₁(J₂⁺Δx₂ + P₂(… + P_K Δz))``;
* optimal (Siciliano-Slotine / Nakamura): ``Δθ₁ = J₁⁺Δx₁``,
  ``Δθ_k = Δθ_{k-1} + (J_k P_{1..k-1})⁺ (Δx_k - J_k Δθ_{k-1})``, then ``+ P_{1..K} Δz``
  with ``P_{1..k}`` the projector on the null space of ``[J₁; …; J_k]``. A lower level
  never changes what a higher level achieves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.validation import as_float_array, check_positive

__all__ = [
    "DEFAULT_RANK_TOL",
    "dls_pinv",
    "null_basis",
    "chain_level",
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
    J: np.ndarray, dx: np.ndarray, damping: float = 0.0, rank_tol: float = DEFAULT_RANK_TOL
) -> tuple[float, float, float, float]:
    """Dual coefficients of the damped pseudo-inverse of a two-row ``J``: ``J⁺ dx = Jᵀ y``.

    ``y = Σ_i u_i (u_iᵀ dx) / (σ_i² + λ²)`` over the singular values
    ``σ_i > rank_tol · σ₁`` of ``J`` (2, n), and ``z`` the same sum over the dropped ones
    (0 where ``λ = 0``): ``y + z = (J Jᵀ + λ² I)⁻¹ dx``, the scaled residual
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
    if math.sqrt(s2sq) > rank_tol * math.sqrt(s1sq):
        p2 = (-sin_t * d0 + cos_t * d1) / (s2sq + lam2)
        return y0 - p2 * sin_t, y1 + p2 * cos_t, 0.0, 0.0
    if lam2 > 0.0:
        p2 = (-sin_t * d0 + cos_t * d1) / (s2sq + lam2)
        return y0, y1, -p2 * sin_t, p2 * cos_t
    return y0, y1, 0.0, 0.0


def dls_solve_2row(
    J: np.ndarray, dx: np.ndarray, damping: float = 0.0, rank_tol: float = DEFAULT_RANK_TOL
) -> np.ndarray:
    """``dls_pinv(J, damping, rank_tol) @ dx`` for a two-row ``J`` (2, n), in closed form.

    ``J⁺ dx = Jᵀ y`` with the kept dual coefficients ``y`` of :func:`dls_dual_2row`, the SVD
    formula of :func:`dls_pinv` term by term. Zero columns of ``J`` give exactly zero
    steps (how CIC drops a joint).

    Parameters
    ----------
    J : (2, n) Jacobian [task units / rad]; dx : (2,) target [task units].
    damping : λ >= 0; rank_tol : relative rank threshold.

    Returns
    -------
    (n,) step [rad].
    """
    y0, y1, _, _ = dls_dual_2row(J, dx, damping, rank_tol)
    return np.array((y0, y1)).dot(J)


def null_basis(J: np.ndarray, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """Orthonormal basis (n, n - rank) of the null space of ``J`` (m, n)."""
    return null_step(J, 0.0, rank_tol)[0]


def _kept(s: np.ndarray, scale: float, rank_tol: float) -> tuple[int, float]:
    """``(rank, scale)`` of a chain level with singular values ``s`` (see :func:`chain_level`)."""
    scale = max(scale, float(s[0])) if s.size else scale
    return (int(np.count_nonzero(s > rank_tol * scale)) if scale > 0.0 else 0), scale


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
    the largest singular value of the chain so far (``σ_max(J_1)``, then
    ``max(scale, σ_max(J_k Z))``): a level that the levels above span to rounding adds no
    rank. The step is ``y = (J_k Z)⁺_λ r`` (p,), its rank relative to its own ``σ_max``
    as in :func:`dls_pinv`.

    Parameters
    ----------
    JZ : (m, p) the level's Jacobian on the null space left by the levels above.
    r : (m,) the level's target less what the levels above achieve [task units].
    damping : λ >= 0; scale : the chain's scale so far (0 at the first level);
    rank_tol : relative rank threshold.

    Returns
    -------
    (y, N, scale)
    """
    m, p = JZ.shape
    if m == 0:
        return np.zeros(p), np.eye(p), scale
    U, s, Vt = np.linalg.svd(JZ, full_matrices=True)
    k = _rank(s, rank_tol)
    sr = s[:k]
    f = sr / (sr * sr + damping * damping) if damping > 0 else 1.0 / sr
    y = Vt[:k].T.dot(f * U[:, :k].T.dot(r))
    kept, scale = _kept(s, scale, rank_tol)
    return y, Vt[kept:].T, scale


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
        if k < last or dz is not None:
            y, N, scale = chain_level(JZ, r, damping, scale, rank_tol)
        elif JZ.shape[0] == 2:
            y = dls_solve_2row(JZ, r, damping, rank_tol)
        else:
            y = _pinv(JZ, damping, rank_tol).dot(r)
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
