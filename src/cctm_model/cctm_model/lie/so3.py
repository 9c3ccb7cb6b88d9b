"""SO(3) in closed form: skew matrices, the exponential and logarithm of rotations, and the
conversions between rotation vectors, axis-angle, roll-pitch-yaw, quaternions and poses
from x y z roll pitch yaw.

Every function accepts a single element or a batch (leading axes) unless it says otherwise.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "skew",
    "unskew",
    "so3_exp",
    "so3_log",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "axis_angle_to_matrix",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "so3_exp_quaternion",
    "pose_from_xyz_rpy",
]

# Below this rotation angle [rad] the exp/log coefficients switch to their Taylor series,
# where the closed forms lose precision to cancellation.
_SMALL_ANGLE = 1e-4


def skew(w: np.ndarray) -> np.ndarray:
    """(..., 3) vectors -> (..., 3, 3) skew-symmetric matrices with skew(a) @ b = a x b."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def unskew(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` (uses the antisymmetric part)."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def _exp_coefficients(theta: np.ndarray):
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3, exact to double precision."""
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)  # placeholder avoids 0/0 in the branch not taken
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: (..., 3) rotation vectors [rad] -> (..., 3, 3) rotation matrices."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    a, b, _ = _exp_coefficients(theta)
    W = skew(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors with angle in [0, pi]."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):  # one rotation away from pi: the same formula in Python floats
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        ct = min(max((r00 + r11 + r22 - 1.0) / 2.0, -1.0), 1.0)
        t = math.acos(ct)
        if t <= np.pi - 1e-3:
            k = 0.5 * (1.0 + t * t / 6.0) if t < _SMALL_ANGLE else 0.5 * t / math.sin(t)
            return np.array([k * (r21 - r12), k * (r02 - r20), k * (r10 - r01)])
    cos_t = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos_t)
    axis_scaled = unskew(R)  # = sin(theta) * axis
    small = theta < _SMALL_ANGLE
    near_pi = theta > np.pi - 1e-3
    safe = np.where(small | near_pi, 1.0, theta)
    w = np.where(
        small[..., None],
        axis_scaled * (1.0 + theta[..., None] ** 2 / 6.0),
        axis_scaled * (safe / np.sin(safe))[..., None],
    )
    if np.any(near_pi):
        # sin(theta) ~ 0 here: recover the axis from the symmetric part R = 2 u u^T - I + O(eps).
        B = (R + np.swapaxes(R, -1, -2)) / 2.0 - cos_t[..., None, None] * np.eye(3)
        diag = np.diagonal(B, axis1=-2, axis2=-1)
        k = np.argmax(diag, axis=-1)
        col = np.take_along_axis(B, k[..., None, None], axis=-1)[..., 0]
        u = col / np.linalg.norm(col, axis=-1, keepdims=True)
        # fix the sign of the axis with the (small but informative) antisymmetric part
        sign = np.sign(np.sum(u * axis_scaled, axis=-1))
        sign = np.where(sign == 0, 1.0, sign)
        w = np.where(near_pi[..., None], u * (sign * theta)[..., None], w)
    return w


def axis_angle_to_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the unit vector ``axis``."""
    axis = np.asarray(axis, dtype=float)
    return so3_exp(axis / np.linalg.norm(axis) * angle)


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] -> rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(x) for x in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _quaternion_candidates() -> tuple[np.ndarray, np.ndarray]:
    """(9, 16) M and (16,) c: R.ravel() @ M + c are the four candidate quaternions (4 x 4,
    row k proportional to the quaternion, well conditioned where component k is largest)."""
    M = np.zeros((3, 3, 4, 4))
    c = np.zeros((4, 4))
    signs = {0: (1, -1, -1), 1: (-1, 1, -1), 2: (-1, -1, 1), 3: (1, 1, 1)}  # diagonals
    for k, sg in signs.items():
        for i in range(3):
            M[i, i, k, k] = sg[i]
        c[k, k] = 1.0
    off = {(0, 1): ((0, 1), (1, 0)), (0, 2): ((0, 2), (2, 0)), (1, 2): ((1, 2), (2, 1))}
    for (a, b), ((i, j), (p, q)) in off.items():  # symmetric parts: x y, x z, y z products
        M[i, j, a, b] = M[p, q, a, b] = M[i, j, b, a] = M[p, q, b, a] = 1.0
    for k, (i, j) in enumerate(((2, 1), (0, 2), (1, 0))):  # antisymmetric: w times x, y, z
        M[i, j, k, 3] = M[i, j, 3, k] = 1.0
        M[j, i, k, 3] = M[j, i, 3, k] = -1.0
    return M.reshape(9, 16), c.reshape(16)


_QUAT_MAP, _QUAT_CONST = _quaternion_candidates()
# The same map as sums of R's entries, term by term in the order of R.ravel() (the order the
# product above adds them in): (k, j) -> ((index, sign), ...) and its constant, for one matrix.
_QUAT_TERMS = tuple(
    tuple(
        (
            tuple((i, float(_QUAT_MAP[i, 4 * k + j])) for i in range(9) if _QUAT_MAP[i, 4 * k + j]),
            float(_QUAT_CONST[4 * k + j]),
        )
        for j in range(4)
    )
    for k in range(4)
)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions [x, y, z, w], w >= 0."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _one_matrix_to_quaternion(R.ravel().tolist())
    shape = R.shape[:-2]
    flat = R.reshape(-1, 9)
    # Four candidate formulas (one linear map of R's entries); each is well conditioned where
    # its component is largest, which the diagonal of the 4 x 4 candidates tells.
    q = (flat @ _QUAT_MAP + _QUAT_CONST).reshape(-1, 4, 4)
    best = np.argmax(q[:, [0, 1, 2, 3], [0, 1, 2, 3]], axis=-1)
    quat = q[np.arange(q.shape[0]), best]
    sq = quat * quat
    # the norm summed in a fixed order, the one-matrix path's, so that both agree bit for bit
    quat /= np.sqrt((sq[:, 0] + sq[:, 2]) + (sq[:, 1] + sq[:, 3]))[:, None]
    quat *= np.where(quat[:, 3:4] < 0, -1.0, 1.0)
    return quat.reshape(*shape, 4)


def _one_matrix_to_quaternion(r: list) -> np.ndarray:
    """matrix_to_quaternion of one matrix given as its 9 entries (row by row), in Python
    floats (a tip orientation per set at 1 kHz): the same operations as the batched path."""

    def candidate(k: int, j: int) -> float:
        terms, const = _QUAT_TERMS[k][j]
        acc = 0.0
        for i, sign in terms:
            acc = acc + r[i] * sign
        return acc + const

    diagonal = [candidate(k, k) for k in range(4)]
    k = max(range(4), key=diagonal.__getitem__)  # the first largest, as argmax
    x, y, z, w = (candidate(k, j) for j in range(4))
    norm = math.sqrt((x * x + z * z) + (y * y + w * w))
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return np.array([x, y, z, w])


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> URDF roll-pitch-yaw (3,) [rad], the inverse of
    :func:`rpy_to_matrix` (pitch in [-pi/2, pi/2]; at the gimbal lock, roll = 0)."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def pose_from_xyz_rpy(values) -> np.ndarray:
    """(4, 4) transform of [x, y, z, roll, pitch, yaw] [m, rad] (URDF convention, as the arm
    YAML's mounts): a camera pose, an extrinsic. ValueError unless 6 finite numbers with
    angles in radians (|angle| <= 4 pi)."""
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ValueError(f"a pose is 6 finite numbers x y z [m] roll pitch yaw [rad], got {v.tolist()}")
    if np.any(np.abs(v[3:]) > 4 * math.pi):
        raise ValueError(f"angles must be in radians (|angle| <= 4 pi), got {v[3:].tolist()}: degrees?")
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(v[3:])
    T[:3, 3] = v[:3]
    return T


def so3_exp_quaternion(w) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of exp(hat(w)) for one rotation vector w (3,)
    [rad]: the rotation by |w| about w / |w|, in closed form without forming the matrix
    (the tip orientation of a backbone at 1 kHz)."""
    wx, wy, wz = (float(c) for c in w)
    t = math.sqrt(wx * wx + wy * wy + wz * wz)
    # sin(t/2) / t, by its series where the quotient loses digits (next term t^4 / 3840)
    k = math.sin(0.5 * t) / t if t > 1e-4 else 0.5 - t * t / 48.0
    c = math.cos(0.5 * t)
    if c < 0:  # the same rotation with w >= 0, as matrix_to_quaternion gives it
        k, c = -k, -c
    return np.array([k * wx, k * wy, k * wz, c])


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions [x, y, z, w] (normalised here) -> (..., 3, 3) rotation matrices;
    a zero quaternion gives NaN."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q / np.where(n > 0, n, np.nan), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )
