"""numpy front-ends of the project's quaternion functions (m4depthu.geometry.rotation), for the
numpy-based generator. (w, x, y, z) Hamilton convention, arrays of shape (..., 4)."""

from __future__ import annotations

import numpy as np
import torch

from m4depthu.geometry import rotation


def _numpy(fn, *arrays: np.ndarray) -> np.ndarray:
    return fn(*(torch.from_numpy(np.asarray(a, dtype=np.float64)) for a in arrays)).numpy()


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply b first, then a)."""
    return _numpy(rotation.quaternion_multiply, a, b)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse for unit quaternions)."""
    return _numpy(rotation.quaternion_conjugate, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3)."""
    return _numpy(rotation.quaternion_to_rotation_matrix, q)


def quat_from_euler_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Body->world quaternion from yaw/pitch/roll in radians (aerospace convention, NED world)."""
    return _numpy(rotation.quaternion_from_euler_zyx, yaw, pitch, roll)
