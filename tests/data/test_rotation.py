from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from sahorizon.data.rotation import (
    actions_from_rot6d,
    actions_to_rot6d,
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rot6d,
    rot6d_to_matrix,
)


def _axes(n, rng):
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def _test_vectors() -> np.ndarray:
    rng = np.random.default_rng(0)
    axes = _axes(200, rng)
    angles = np.concatenate(
        [
            [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1.5e-4, 1e-3],
            np.pi - np.array([0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3]),
            rng.uniform(0, np.pi, size=187),
        ]
    )
    vecs = axes * angles[:, None]
    # exact top-down grasp orientations (angle exactly π about axis-aligned / diagonal axes)
    extra = np.pi * np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1 / np.sqrt(2), 1 / np.sqrt(2), 0]])
    return np.concatenate([vecs, extra])


def test_axis_angle_to_matrix_matches_scipy():
    v = _test_vectors()
    np.testing.assert_allclose(axis_angle_to_matrix(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12)


def test_matrix_is_orthonormal():
    m = axis_angle_to_matrix(_test_vectors())
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)


def test_axis_angle_round_trip_near_zero_and_pi():
    v = _test_vectors()
    m = axis_angle_to_matrix(v)
    back = matrix_to_axis_angle(m)
    # compare rotations, since at π the vector's sign is ambiguous
    assert np.max(np.abs(axis_angle_to_matrix(back) - m)) < 1e-9
    # away from π the vector itself must come back
    angle = np.linalg.norm(v, axis=1)
    away = angle < np.pi - 1e-3
    np.testing.assert_allclose(back[away], v[away], atol=1e-9)
    assert np.all(np.linalg.norm(back, axis=1) <= np.pi + 1e-12)


def test_matrix_to_axis_angle_near_pi_is_accurate():
    # arccos-based formulas lose ~sqrt(eps) here; the quaternion route must not
    axis = np.array([0.6, -0.8, 0.0])
    for eps in (1e-5, 1e-8, 1e-11):
        v = axis * (np.pi - eps)
        back = matrix_to_axis_angle(axis_angle_to_matrix(v))
        np.testing.assert_allclose(back, v, atol=1e-9)


def test_rot6d_is_first_two_columns_and_round_trips():
    m = axis_angle_to_matrix(_test_vectors())
    r6 = matrix_to_rot6d(m)
    assert r6.shape == (m.shape[0], 6)
    np.testing.assert_array_equal(r6[:, :3], m[:, :, 0])
    np.testing.assert_array_equal(r6[:, 3:], m[:, :, 1])
    assert np.max(np.abs(rot6d_to_matrix(r6) - m)) < 1e-12


def test_rot6d_gram_schmidt_projects_noisy_input():
    rng = np.random.default_rng(1)
    m = axis_angle_to_matrix(_axes(50, rng) * rng.uniform(0, np.pi, size=(50, 1)))
    noisy = matrix_to_rot6d(m) * rng.uniform(0.5, 2.0, size=(50, 1)) + rng.normal(scale=1e-3, size=(50, 6))
    out = rot6d_to_matrix(noisy)
    np.testing.assert_allclose(out @ np.swapaxes(out, -1, -2), np.broadcast_to(np.eye(3), out.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(out), 1.0, atol=1e-12)
    assert np.max(np.abs(out - m)) < 1e-2
    with pytest.raises(ValueError, match="parallel"):
        rot6d_to_matrix(np.array([1.0, 0, 0, 2.0, 0, 0]))


def test_actions_round_trip_batched():
    rng = np.random.default_rng(2)
    v = _test_vectors()
    n = v.shape[0]
    actions = np.concatenate([rng.normal(size=(n, 3)), v, rng.uniform(-1, 1, size=(n, 1))], axis=1)
    actions = actions.reshape(-1, 3, 7)  # (B, T, 7): leading dims are batched
    a10 = actions_to_rot6d(actions)
    assert a10.shape == actions.shape[:-1] + (10,)
    back = actions_from_rot6d(a10)
    assert back.shape == actions.shape
    np.testing.assert_array_equal(back[..., :3], actions[..., :3])
    np.testing.assert_array_equal(back[..., 6], actions[..., 6])
    err = axis_angle_to_matrix(back[..., 3:6]) - axis_angle_to_matrix(actions[..., 3:6])
    assert np.max(np.abs(err)) < 1e-9


def test_shape_errors():
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        actions_to_rot6d(np.zeros((4, 6)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 10\)"):
        actions_from_rot6d(np.zeros((4, 7)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        matrix_to_axis_angle(np.zeros((3, 4)))


def test_mean_quaternion_ignores_signs_and_to_hemisphere_removes_flips():
    from sahorizon.data.rotation import canonical_quats, mean_quaternion, sign_flips, to_hemisphere

    rng = np.random.default_rng(0)
    # Square's nut-to-hand quaternion at the grasp: x ≈ ±1, the sign picked per frame.
    q = np.array([1.0, 0.0, 0.0, 0.0]) + 0.05 * rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    flipped = q * rng.choice([-1.0, 1.0], size=(200, 1))
    ref = mean_quaternion(flipped)
    assert np.allclose(ref, mean_quaternion(q), atol=1e-9) and ref[0] > 0.99
    on = to_hemisphere(flipped, ref)
    assert np.allclose(on, q)  # every frame back on the +x side
    assert sign_flips(on).size == 0 and sign_flips(q).size == 0
    assert np.array_equal(sign_flips(flipped), np.where((flipped[1:, 0] > 0) != (flipped[:-1, 0] > 0))[0] + 1)
    # Only the named slice of the named key changes; numpy and torch agree; the input is not changed.
    obs = np.concatenate([np.ones((200, 3)), flipped, np.full((200, 2), -1.0)], axis=1).astype(np.float32)
    refs = (("object", 3, tuple(ref)),)
    out = canonical_quats(obs, "object", refs)
    assert np.allclose(out[:, 3:7], q, atol=1e-6) and (out[:, :3] == 1).all() and (out[:, 7:] == -1).all()
    assert np.allclose(obs[:, 3:7], flipped.astype(np.float32)) and out.dtype == np.float32
    assert canonical_quats(obs, "robot0_eef_quat", refs) is obs
    as_torch = canonical_quats(torch.from_numpy(obs), "object", refs)
    assert np.allclose(as_torch.numpy(), out, atol=1e-6)
    with pytest.raises(ValueError, match="at least one"):
        mean_quaternion(np.zeros((0, 4)))
