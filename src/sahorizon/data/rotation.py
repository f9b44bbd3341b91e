"""Rotation conversions for OSC pose actions (numpy, float64, batched over leading dims).

Why: a policy regressing axis-angle directly sees a discontinuity where the vector flips at
angle π, and top-down grasps live right there. Zhou et al. (2019, "On the Continuity of Rotation
Representations in Neural Networks") show that the first two columns of the rotation matrix
(6 numbers) are a continuous representation; Gram–Schmidt maps any non-degenerate 6-vector back
to a rotation. Policies train on ``[pos(3), rot6d(6), gripper(1)]`` and the executor converts
back to robosuite's ``[pos(3), axis_angle(3), gripper(1)]`` before stepping.

Convention: ``rot6d = [R[:, 0], R[:, 1]]`` (columns). pytorch3d / Diffusion Policy take the
first two *rows* instead; both are continuous, but they are not interchangeable.
"""

from __future__ import annotations

import numpy as np

QuatRefs = tuple[tuple[str, int, tuple[float, ...]], ...]  # (obs key, start, (x, y, z, w) reference) each

# Below this angle (radians) the closed-form ratios sin(θ)/θ etc. are replaced by their
# Taylor series: the direct formulas lose all precision as θ → 0.
_SMALL_ANGLE = 1e-4


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: ``(..., 3)`` rotation vectors (axis · angle) -> ``(..., 3, 3)``."""
    v = _as_float(axis_angle, 3, "axis_angle")
    theta2 = np.sum(v * v, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # R = I + a K + b K², with a = sin θ / θ, b = (1 - cos θ) / θ², K = [v]_×.
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = _skew(v)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 3)`` rotation vectors with angle in ``[0, π]``.

    Goes through a unit quaternion built with Shepperd's method (pivot on the largest of
    ``w², x², y², z²``), then ``θ = 2·atan2(|xyz|, w)``. Unlike ``arccos((tr R - 1) / 2)``, this
    is well conditioned near 0 and near π. At exactly π, ``v`` and ``-v`` are the same rotation;
    either may come back.
    """
    q = matrix_to_quaternion(matrix)
    w = q[..., 0]
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)  # w >= 0 after canonicalisation, so angle in [0, π]
    small = s < 0.5 * _SMALL_ANGLE
    safe_s = np.where(small, 1.0, s)
    safe_w = np.where(small, w, 1.0)
    # angle / s -> 2/w · (1 - s²/(3w²)) as s -> 0 (series of atan); w ≈ 1 there.
    scale = np.where(small, 2.0 / safe_w * (1.0 - s * s / (3.0 * safe_w * safe_w)), angle / safe_s)
    return xyz * scale[..., None]


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(..., 4)`` unit quaternions ``(w, x, y, z)`` with ``w >= 0``.

    The ``w >= 0`` sign choice (q ≡ -q) is what makes ``matrix_to_axis_angle`` return angles
    in ``[0, π]``. Note robosuite's observations use ``(x, y, z, w)`` order; this helper is
    internal bookkeeping, not an observation convention.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"matrix must have shape (..., 3, 3), got {m.shape}")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4·(w², x², y², z²), each from the diagonal; the largest gives a well-conditioned divisor.
    sq = np.stack(
        [1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22],
        axis=-1,
    )
    # Off-diagonal combinations: 4·wx, 4·wy, 4·wz, 4·xy, 4·xz, 4·yz.
    wx = m[..., 2, 1] - m[..., 1, 2]
    wy = m[..., 0, 2] - m[..., 2, 0]
    wz = m[..., 1, 0] - m[..., 0, 1]
    xy = m[..., 0, 1] + m[..., 1, 0]
    xz = m[..., 0, 2] + m[..., 2, 0]
    yz = m[..., 1, 2] + m[..., 2, 1]
    # Candidate (unnormalised, scaled by 4·pivot) quaternions, one per pivot.
    cands = np.stack(
        [
            np.stack([sq[..., 0], wx, wy, wz], axis=-1),
            np.stack([wx, sq[..., 1], xy, xz], axis=-1),
            np.stack([wy, xy, sq[..., 2], yz], axis=-1),
            np.stack([wz, xz, yz, sq[..., 3]], axis=-1),
        ],
        axis=-2,
    )  # (..., 4 pivots, 4)
    pivot = np.argmax(sq, axis=-1)
    q = np.take_along_axis(cands, pivot[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def matrix_to_rot6d(matrix: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(..., 6)``: the first two columns, ``[R[:, 0], R[:, 1]]``."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"matrix must have shape (..., 3, 3), got {m.shape}")
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(rot6d: np.ndarray) -> np.ndarray:
    """``(..., 6)`` -> ``(..., 3, 3)`` by Gram–Schmidt on the two columns, third = cross product.

    Network outputs are not orthonormal; Gram–Schmidt projects them onto SO(3). Degenerate
    inputs (zero or parallel columns) raise rather than silently returning NaN.
    """
    r = _as_float(rot6d, 6, "rot6d")
    a1, a2 = r[..., :3], r[..., 3:]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if np.any(n1 < 1e-12):
        raise ValueError("rot6d has a zero first column; cannot orthonormalise")
    b1 = a1 / n1
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(u2, axis=-1, keepdims=True)
    if np.any(n2 < 1e-12):
        raise ValueError("rot6d columns are parallel (or the second is zero); cannot orthonormalise")
    b2 = u2 / n2
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def actions_to_rot6d(actions: np.ndarray) -> np.ndarray:
    """``(..., 7)`` ``[pos, axis_angle, gripper]`` -> ``(..., 10)`` ``[pos, rot6d, gripper]``."""
    a = _as_float(actions, 7, "actions")
    rot = matrix_to_rot6d(axis_angle_to_matrix(a[..., 3:6]))
    return np.concatenate([a[..., :3], rot, a[..., 6:7]], axis=-1)


def actions_from_rot6d(actions: np.ndarray) -> np.ndarray:
    """``(..., 10)`` ``[pos, rot6d, gripper]`` -> ``(..., 7)`` ``[pos, axis_angle, gripper]``.

    Axis-angles come back with angle in ``[0, π]``: an input rotation vector longer than π
    returns as its shorter equivalent (same rotation, different vector).
    """
    a = _as_float(actions, 10, "actions")
    aa = matrix_to_axis_angle(rot6d_to_matrix(a[..., 3:9]))
    return np.concatenate([a[..., :3], aa, a[..., 9:10]], axis=-1)


def mean_quaternion(quats: np.ndarray) -> np.ndarray:
    """``(N, 4)`` unit quaternions (any component order; ``q`` and ``-q`` alike) -> ``(4,)`` their
    sign-free mean: the principal eigenvector of ``Σ q qᵀ`` (Markley et al. 2007), returned with its
    largest-magnitude component positive."""
    q = _as_float(quats, 4, "quats").reshape(-1, 4)
    if len(q) == 0:
        raise ValueError("mean_quaternion needs at least one quaternion")
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]  # the largest eigenvalue's
    return mean if mean[np.argmax(np.abs(mean))] > 0 else -mean


def to_hemisphere(quats, ref):
    """``(..., 4)`` quaternions, each negated where its dot product with ``ref`` ``(4,)`` is negative
    (``q`` and ``-q`` are one rotation), for numpy arrays and torch tensors alike.

    Why: robosuite's quaternion observations pick a sign per frame, so one that sits near ``w = 0``
    (Square's nut-to-hand quaternion at the grasp, ``x ≈ ±1``) flips between frames while nothing
    moves. On the hemisphere of a reference (the demonstrations' mean, :func:`mean_quaternion`) it is
    continuous except 180° away from that reference.
    """
    return quats * (1.0 - 2.0 * ((quats @ ref) < 0))[..., None]


def sign_flips(quats: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """``(T, 4)`` quaternions of consecutive frames -> the frames ``t`` where ``|q_t - q_{t-1}|``
    exceeds ``threshold``: a sign flip, since a control step never turns the hand or an object far
    enough to move a unit quaternion by 0.5 (~60°), while a flip near ``±e_i`` moves it by ~2."""
    q = _as_float(quats, 4, "quats")
    return np.where(np.linalg.norm(np.diff(q, axis=0), axis=-1) > threshold)[0] + 1


def canonical_quats(x, key: str, quat_refs: QuatRefs):
    """``x`` ``(..., D)``, observation ``key`` (numpy array or torch tensor), with each quaternion that
    ``quat_refs`` (``(key, start, ref)``) names in it put on its reference's hemisphere
    (:func:`to_hemisphere`); ``x`` itself when it names none."""
    mine = [(start, ref) for ref_key, start, ref in quat_refs if ref_key == key]
    if not mine:
        return x
    torch_like = hasattr(x, "new_tensor")  # a torch tensor, without importing torch here
    x = x.clone() if torch_like else np.array(x, copy=True)
    for start, ref in mine:
        r = x.new_tensor(ref) if torch_like else np.asarray(ref, dtype=x.dtype)
        x[..., start:start + 4] = to_hemisphere(x[..., start:start + 4], r)
    return x


def _skew(v: np.ndarray) -> np.ndarray:
    """``(..., 3)`` -> ``(..., 3, 3)`` cross-product matrices ``[v]_×``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)],
        axis=-2,
    )


def _as_float(x: np.ndarray, last_dim: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != last_dim:
        raise ValueError(f"{name} must have shape (..., {last_dim}), got {arr.shape}")
    return arr
