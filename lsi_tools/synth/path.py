"""The trolley's drive: capture locations about 1 m apart, and a 100 Hz world_from_rig trajectory.

The drive repeats two tours of the floor (scene.py): tour A goes round the ring corridor with dead-end
detours into room A and both stairwells; tour B crosses room B. Each pass is shifted sideways a little,
so later passes revisit places from new viewpoints and every tour closes a loop.

Timing: the trolley STOPS at each location for ``STOP_S`` and moves between stops (smooth-step speed
profile, slerped heading). Shots happen inside the stop at times off the 100 Hz sample grid, so
interpolating the trajectory at a shot reproduces the stop pose exactly (both bracketing samples equal it)
while the interpolation is still exercised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lsi_tools.core.geometry import quat_canonical, quat_multiply
from lsi_tools.core.interpolate import slerp

TOUR_A = [(1.25, 1.25), (6.25, 1.25), (6.25, 5.0), (6.25, 1.25), (20.75, 1.25), (20.75, 5.0), (24.5, 5.0),
          (20.75, 5.0), (20.75, 8.75), (1.25, 8.75), (1.25, 5.0), (-2.5, 5.0), (1.25, 5.0), (1.25, 1.25)]
TOUR_B = [(1.25, 1.25), (1.25, 8.75), (13.75, 8.75), (13.75, 5.5), (16.75, 4.5), (16.75, 1.25), (1.25, 1.25)]
PASS_SHIFT_M = (0.0, 0.35, -0.35, 0.2, -0.2)     # sideways shift of pass p: PASS_SHIFT_M[p % 5] * (1, 0.7)
SPACING_M = 1.0
RATE_HZ = 100.0
STOP_S = 0.6
SHOT_AFTER_S = 0.2013        # first shot after the stop begins; camera k fires 0.7 ms * k later
LEAD_S = 0.5                 # trajectory starts this long before the first stop, ends as long after the last


@dataclass(frozen=True)
class Drive:
    q_world_from_rig: np.ndarray   # (N, 4) pose at each stop
    t_world_from_rig: np.ndarray   # (N, 3)
    stop_start: np.ndarray         # (N,) seconds
    traj_time: np.ndarray          # (K,) 100 Hz sample times
    traj_q: np.ndarray             # (K, 4) world_from_rig
    traj_t: np.ndarray             # (K, 3)


def _polyline(length: float) -> np.ndarray:
    """Waypoints of enough passes to cover ``length`` metres."""
    pts: list[np.ndarray] = []
    total, p = 0.0, 0
    while total < length:
        shift = PASS_SHIFT_M[p % len(PASS_SHIFT_M)] * np.array([1.0, 0.7])
        tour = np.array(TOUR_A if p % 2 == 0 else TOUR_B) + shift
        seg = np.concatenate([pts[-1][-1:], tour]) if pts else tour
        total += np.linalg.norm(np.diff(seg, axis=0), axis=1).sum()
        pts.append(tour)
        p += 1
    return np.concatenate(pts)


def _yaw_quat(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """world_from_rig = Rz(yaw) Ry(pitch) Rx(roll) as (N, 4) quaternions."""
    z = np.zeros_like(yaw)
    qz = np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=1)
    qy = np.stack([np.cos(pitch / 2), z, np.sin(pitch / 2), z], axis=1)
    qx = np.stack([np.cos(roll / 2), np.sin(roll / 2), z, z], axis=1)
    return quat_canonical(quat_multiply(qz, quat_multiply(qy, qx)))


def capture_locations(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) rig origins on the floor and (N, 4) world_from_rig rotations, about 1 m apart along the drive."""
    way = _polyline(n * SPACING_M + 2.0)
    seg = np.diff(way, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    way0, seg, seg_len = way[:-1][keep], seg[keep], seg_len[keep]
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.arange(n) * SPACING_M + rng.uniform(-0.08, 0.08, n)
    s[0] = 0.0
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    direction = seg[k] / seg_len[k, None]
    xy = way0[k] + direction * (s - cum[k])[:, None]
    xy += np.stack([-direction[:, 1], direction[:, 0]], axis=1) * rng.normal(0, 0.03, n)[:, None]
    yaw = np.arctan2(direction[:, 1], direction[:, 0]) + np.radians(rng.normal(0, 1.0, n))
    q = _yaw_quat(yaw, np.radians(rng.normal(0, 0.2, n)), np.radians(rng.normal(0, 0.2, n)))
    return np.column_stack([xy, np.zeros(n)]), q


def drive(n: int, rng: np.random.Generator, t0: float = 100.0) -> Drive:
    """Stops, their timing and the 100 Hz trajectory through them."""
    t_stop, q_stop = capture_locations(n, rng)
    dist = np.linalg.norm(np.diff(t_stop, axis=0), axis=1)
    turn = 2 * np.arccos(np.clip(np.abs(np.sum(q_stop[:-1] * q_stop[1:], axis=1)), 0, 1))
    move = 0.3 + np.maximum(dist / 0.8, turn / (np.pi / 2)) + rng.uniform(0.0, 0.05, n - 1)
    stop_start = t0 + LEAD_S + np.concatenate([[0.0], np.cumsum(STOP_S + move)])
    end = stop_start[-1] + STOP_S + LEAD_S
    # Sample k at (t0 * rate + k) / rate: the float nearest each grid time, which prints short.
    times = (round(t0 * RATE_HZ) + np.arange(int(np.floor((end - t0) * RATE_HZ)) + 1)) / RATE_HZ
    i = np.clip(np.searchsorted(stop_start, times, side="right") - 1, 0, n - 1)
    stop_end = stop_start + STOP_S
    moving = (times > stop_end[i]) & (i < n - 1)
    j = np.minimum(i + 1, n - 1)
    f = np.where(moving, (times - stop_end[i]) / np.where(moving, stop_start[j] - stop_end[i], 1.0), 0.0)
    f = f * f * (3 - 2 * f)  # smooth-step: the trolley accelerates out of a stop and brakes into the next
    q = slerp(q_stop[i], q_stop[j], f)
    q[~moving] = q_stop[i[~moving]]
    t = t_stop[i] + f[:, None] * (t_stop[j] - t_stop[i])
    t[~moving] = t_stop[i[~moving]]
    return Drive(q_stop, t_stop, stop_start, times, q, t)


def shot_times(stop_start: np.ndarray, n_cams: int) -> np.ndarray:
    """(N, C) trajectory-clock times at which each camera fires during each stop."""
    return stop_start[:, None] + SHOT_AFTER_S + 0.0007 * np.arange(n_cams)[None, :]
