"""Message conversions of cctm_model.ros.convert, against an independent rotation source
(scipy's Rotation) and by round trip."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cctm_model.ros.convert import matrix_from_pose, pose_from_matrix, poses_from_matrices


def _transforms(rng, n):
    rots = list(Rotation.random(n - 3, random_state=rng)) + [
        Rotation.from_rotvec(np.pi * np.eye(3)[k]) for k in range(3)
    ]
    Ts = np.tile(np.eye(4), (n, 1, 1))
    Ts[:, :3, :3] = np.stack([r.as_matrix() for r in rots])
    Ts[:, :3, 3] = rng.uniform(-0.5, 0.5, (n, 3))
    return Ts, rots


def test_batched_poses_carry_the_positions_and_scipys_quaternions():
    rng = np.random.default_rng(3)
    Ts, rots = _transforms(rng, 40)  # random, plus half turns about x, y, z (w = 0)
    poses = poses_from_matrices(Ts)
    assert len(poses) == 40
    for pose, T, r in zip(poses, Ts, rots):
        q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
        want = r.as_quat()  # [x, y, z, w]
        assert np.allclose(q, want, atol=1e-12) or np.allclose(q, -want, atol=1e-12)  # q and -q: one rotation
        assert q[3] >= 0
        assert type(pose.position.x) is float and type(q[0].item()) is float
        np.testing.assert_allclose(
            [pose.position.x, pose.position.y, pose.position.z], T[:3, 3], rtol=0, atol=0
        )
        np.testing.assert_allclose(matrix_from_pose(pose), T, atol=1e-12)


def test_single_pose_equals_its_batch_of_one():
    rng = np.random.default_rng(4)
    Ts, _ = _transforms(rng, 5)
    for T in Ts:
        assert pose_from_matrix(T) == poses_from_matrices(T[None])[0]
