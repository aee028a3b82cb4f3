"""Unit quaternions in (w, x, y, z) order (Hamilton convention) and rotation matrices.

All functions broadcast over leading dimensions and never normalise their input: the callers
(datasets, pose helpers) validate that quaternions are unit.
"""

from __future__ import annotations

import torch


def quaternion_to_rotation_matrix(quaternion: torch.Tensor) -> torch.Tensor:
    """Active rotation matrix of a quaternion.

    Args:
        quaternion: (..., 4) as (w, x, y, z), assumed unit (not normalised here).

    Returns:
        (..., 3, 3) rotation matrix R such that ``v' = R @ v``.
    """
    w, x, y, z = quaternion.unbind(-1)
    rows = (
        torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    )
    return torch.stack(rows, -2)


def as_rotation_matrix(rotation: torch.Tensor) -> torch.Tensor:
    """A rotation given as a (..., 4) quaternion (w, x, y, z) or already as its (..., 3, 3) matrix,
    as the (..., 3, 3) matrix. The geometry functions accept both, so that a caller that applies
    one rotation at several map sizes converts it once."""
    if rotation.shape[-2:] == (3, 3):
        return rotation
    if rotation.shape[-1] != 4:
        raise ValueError(
            "rotation must be (..., 4) quaternions (w, x, y, z) or (..., 3, 3) matrices, got shape "
            f"{tuple(rotation.shape)}"
        )
    return quaternion_to_rotation_matrix(rotation)


def quaternion_multiply(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``q1 ⊗ q2`` (apply q2 first, then q1), both (..., 4) as (w, x, y, z)."""
    w1, x1, y1, z1 = q1.unbind(-1)
    w2, x2, y2, z2 = q2.unbind(-1)
    return torch.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        -1,
    )


def quaternion_conjugate(quaternion: torch.Tensor) -> torch.Tensor:
    """Conjugate (the inverse of a unit quaternion), (..., 4) as (w, x, y, z)."""
    return quaternion * quaternion.new_tensor([1.0, -1.0, -1.0, -1.0])


def quaternion_rotate(quaternion: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
    """Rotate 3-vectors by unit quaternions: ``R(q) @ v``; q (..., 4), v (..., 3)."""
    return (quaternion_to_rotation_matrix(quaternion) @ vector.unsqueeze(-1)).squeeze(-1)


def rotation_matrix_to_quaternion(matrix: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (w, x, y, z) with w >= 0 of rotation matrices (..., 3, 3).

    Uses the numerically stable branch per element (largest diagonal term).
    """
    m = matrix
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = torch.stack(
        [
            torch.stack(
                [1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
            ),
            torch.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
                ],
                -1,
            ),
        ],
        -2,
    )  # (..., 4 branches, 4)
    diagonal = torch.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = diagonal.argmax(-1, keepdim=True)
    q = torch.gather(candidates, -2, best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_from_euler_zyx(yaw: torch.Tensor, pitch: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """Body->world quaternion (w, x, y, z) = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll) (aerospace, NED world).

    Angles in radians, broadcast together; positive pitch = nose up, positive yaw = turn right.
    """
    cy, sy = torch.cos(yaw / 2), torch.sin(yaw / 2)
    cp, sp = torch.cos(pitch / 2), torch.sin(pitch / 2)
    cr, sr = torch.cos(roll / 2), torch.sin(roll / 2)
    q = torch.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        -1,
    )
    return q / q.norm(dim=-1, keepdim=True)
