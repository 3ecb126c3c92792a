"""Rotations, rigid and similarity transforms, and trajectory interpolation, vectorised over N poses.

Conventions (see FORMATS.md): ``a_from_b`` maps points of frame b into frame a,
``p_a = R_a_from_b @ p_b + t_a_from_b``. Quaternions are (w, x, y, z) arrays of shape (N, 4); a pose is a
pair (q, t) of (N, 4) and (N, 3) float64 arrays. Nothing here loops over poses in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lsi_tools.core.errors import LsiError


class DegenerateInputError(LsiError):
    """The input does not determine the requested quantity (too few or collinear points, ...)."""


def _q(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=np.float64).reshape(-1, 4)


def _v(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- quaternions
def quat_norm(q: np.ndarray) -> np.ndarray:
    return np.linalg.norm(_q(q), axis=1)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = _q(q)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Choose the sign with w > 0; for w == 0 the first non-zero of x, y, z is made positive."""
    q = _q(q).copy()
    flip = q[:, 0] < 0
    zero = np.flatnonzero(q[:, 0] == 0)
    if len(zero):  # rare (half turns): decide by the first non-zero vector component
        v = q[zero, 1:]
        first = v[np.arange(len(zero)), np.argmax(v != 0, axis=1)]
        flip[zero] = first < 0
    q[flip] *= -1.0
    return q


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return _q(q) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (rotation b first, then a)."""
    a, b = _q(a), _q(b)
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices."""
    w, x, y, z = _q(q).T
    r = np.empty((len(w), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> canonical (N, 4) quaternions (Shepperd's method, stable everywhere)."""
    r = np.asarray(r, dtype=np.float64).reshape(-1, 3, 3)
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    trace = m00 + m11 + m22
    # Pick, per matrix, the largest of 4w^2, 4x^2, 4y^2, 4z^2 as the pivot to avoid cancellation.
    cand = np.stack([trace, m00, m11, m22], axis=1)
    pivot = np.argmax(cand, axis=1)
    q = np.empty((len(r), 4))
    for k in range(4):  # four pivot cases, each vectorised over its poses
        sel = pivot == k
        if not np.any(sel):
            continue
        m = r[sel]
        if k == 0:
            s = np.sqrt(1.0 + trace[sel]) * 2
            q[sel] = np.stack([0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s,
                               (m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1)
        elif k == 1:
            s = np.sqrt(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2]) * 2
            q[sel] = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s,
                               (m[:, 0, 1] + m[:, 1, 0]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1)
        elif k == 2:
            s = np.sqrt(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2]) * 2
            q[sel] = np.stack([(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s,
                               0.25 * s, (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1)
        else:
            s = np.sqrt(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1]) * 2
            q[sel] = np.stack([(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s,
                               (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s], axis=1)
    return quat_canonical(quat_normalize(q))


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) vectors by (N, 4) quaternions (or one of either, broadcast)."""
    return (quat_to_matrix(q) @ _v(v)[:, :, None])[:, :, 0]


# --------------------------------------------------------------------------- rigid poses
def compose(q_ab: np.ndarray, t_ab: np.ndarray, q_bc: np.ndarray, t_bc: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """a_from_c = a_from_b * b_from_c. Either side may be a single pose broadcast over N."""
    q_ac = quat_canonical(quat_multiply(q_ab, q_bc))
    t_ac = quat_rotate(q_ab, t_bc) + _v(t_ab)
    return q_ac, t_ac


def invert(q: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """b_from_a from a_from_b."""
    qi = quat_canonical(quat_conjugate(q))
    return qi, -quat_rotate(qi, t)


def orthonormalize(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation (Frobenius sense, via SVD) to each (3, 3) block, and how far each block was from it.

    Returns (rotations, deviation) where deviation[i] = max |r_i - rot_i| over the 9 entries. A block with
    det <= 0 (a reflection or worse) is not a near-rotation; it gets deviation inf.
    """
    r = np.asarray(r, dtype=np.float64).reshape(-1, 3, 3)
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    rot = u @ vt
    dev = np.abs(r - rot).max(axis=(1, 2))
    dev[np.linalg.det(r) <= 0] = np.inf
    return rot, dev


# --------------------------------------------------------------------------- errors
def rotation_error_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle between rotations in degrees: 2*acos(|<q1, q2>|), the evaluation convention.

    Computed as 2*atan2(|vec(conj(q1) q2)|, |w(conj(q1) q2)|), which is the same angle but keeps full
    precision near zero, where acos loses half the digits (1e-8 rad floor instead of 1e-16).
    """
    r = quat_multiply(quat_conjugate(quat_normalize(q1)), quat_normalize(q2))
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(r[:, 1:], axis=1), np.abs(r[:, 0])))


def position_error(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    return np.linalg.norm(_v(t1) - _v(t2), axis=1)


def optical_axis(q_world_from_cam: np.ndarray) -> np.ndarray:
    """Camera z axis (the viewing direction) in the world frame, (N, 3)."""
    return quat_to_matrix(q_world_from_cam)[:, :, 2]


@dataclass(frozen=True)
class Sim3:
    """b_from_a similarity: p_b = scale * R(q) @ p_a + t. One transform (not one per pose)."""

    scale: float
    q: np.ndarray  # (4,) w, x, y, z
    t: np.ndarray  # (3,)

    @staticmethod
    def identity() -> Sim3:
        return Sim3(1.0, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))

    @staticmethod
    def from_matrix(m: np.ndarray) -> Sim3:
        m = np.asarray(m, dtype=np.float64)
        sr = m[:3, :3]
        scale = float(np.cbrt(np.linalg.det(sr)))
        return Sim3(scale, matrix_to_quat(sr / scale)[0], m[:3, 3].copy())

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.scale * quat_to_matrix(self.q)[0]
        m[:3, 3] = self.t
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        p = _v(points)
        return self.scale * (p @ quat_to_matrix(self.q)[0].T) + self.t

    def apply_poses(self, q_a_from_cam: np.ndarray, centre_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """b_from_cam for cameras given as a_from_cam (rotation, centre); scale moves centres only."""
        q = quat_canonical(quat_multiply(self.q, q_a_from_cam))
        return q, self.apply(centre_a)

    def compose(self, other: Sim3) -> Sim3:
        """self * other (other applied first)."""
        q = quat_canonical(quat_multiply(self.q, other.q))[0]
        t = self.scale * (quat_to_matrix(self.q)[0] @ other.t) + self.t
        return Sim3(self.scale * other.scale, q, t)

    def inverse(self) -> Sim3:
        qi = quat_canonical(quat_conjugate(self.q))[0]
        return Sim3(1.0 / self.scale, qi, -(quat_to_matrix(qi)[0] @ self.t) / self.scale)

    def to_json(self) -> dict[str, object]:
        return {"scale": float(self.scale), "q_wxyz": [float(v) for v in self.q], "t": [float(v) for v in self.t]}

    @staticmethod
    def from_json(d: dict[str, object]) -> Sim3:
        return Sim3(float(d["scale"]), np.asarray(d["q_wxyz"], float), np.asarray(d["t"], float))  # type: ignore[arg-type]


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[Sim3, np.ndarray]:
    """Least-squares dst_from_src (Umeyama 1991) from point pairs; returns the transform and residuals (m).

    Needs at least 3 points that are not collinear.
    """
    src, dst = _v(src), _v(dst)
    if len(src) != len(dst):
        raise DegenerateInputError(f"{len(src)} source points but {len(dst)} destination points")
    if len(src) < 3:
        raise DegenerateInputError(f"need at least 3 point pairs, got {len(src)}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    sv = np.linalg.svd(xs, compute_uv=False)
    if sv[1] <= 1e-9 * max(sv[0], 1e-300):
        raise DegenerateInputError("the source points are collinear (or coincide): the rotation is undetermined")
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1
    r = u @ s @ vt
    var_s = (xs ** 2).sum() / len(src)
    scale = float(np.trace(np.diag(d) @ s) / var_s) if with_scale else 1.0
    t = mu_d - scale * r @ mu_s
    sim = Sim3(scale, matrix_to_quat(r)[0], t)
    return sim, np.linalg.norm(sim.apply(src) - dst, axis=1)


# --------------------------------------------------------------------------- camera orientation facts
def elevation_deg(q_world_from_cam: np.ndarray) -> np.ndarray:
    """Elevation of the optical axis above the world's horizontal plane (world z up), degrees."""
    axis = optical_axis(q_world_from_cam)
    return np.degrees(np.arcsin(np.clip(axis[:, 2], -1.0, 1.0)))


def upright_quarter_turns(q_world_from_cam: np.ndarray) -> np.ndarray:
    """k for ``np.rot90(image, k)`` (counter-clockwise quarter turns) that puts world up at the image top.

    World up (z) is expressed in camera axes; the image-plane axis it is closest to decides: -y (already
    upright) 0, +x 1, +y 2, -x 3. Meaningless for a camera looking straight up or down.
    """
    up_cam = np.einsum("nji,j->ni", quat_to_matrix(q_world_from_cam), np.array([0.0, 0.0, 1.0]))
    ux, uy = up_cam[:, 0], up_cam[:, 1]
    k = np.where(np.abs(ux) > np.abs(uy), np.where(ux > 0, 1, 3), np.where(uy < 0, 0, 2))
    return k.astype(np.int8)
