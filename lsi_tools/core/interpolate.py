"""Interpolating a trajectory at query times: slerp on rotation, linear on the device centre.

Vectorised and chunked (no Python work per query). Queries outside the trajectory or inside a gap longer
than a bound are refused with a reason code, never extrapolated (FORMATS.md: interpolate the CENTRE, not the
translation of a device_from_world transform).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lsi_tools.core.geometry import _q, _v, quat_canonical, quat_normalize


def slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spherical interpolation, w in [0, 1], along the shorter arc; exact endpoints at w = 0 and w = 1."""
    return _slerp_unit(quat_normalize(q0), quat_normalize(q1), np.asarray(w, dtype=np.float64).reshape(-1))


def _slerp_unit(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """slerp for unit quaternions of equal length M; written for speed (one pass per quantity, no copies
    of (M, 4) arrays beyond the result)."""
    q0, q1 = np.broadcast_arrays(q0, q1)
    w = np.broadcast_to(w, (len(q0),))
    dot = np.einsum("ij,ij->i", q0, q1)
    sign = np.where(dot < 0, -1.0, 1.0)
    dot *= sign
    theta = np.arccos(np.minimum(dot, 1.0))
    a, b = _slerp_weights(theta, np.sin(theta), w)
    b *= sign
    out = a[:, None] * q0 + b[:, None] * q1
    out /= np.sqrt(np.einsum("ij,ij->i", out, out))[:, None]
    at0, at1 = w == 0.0, w == 1.0
    out[at0] = q0[at0]
    out[at1] = q1[at1]
    return quat_canonical(out)


def _slerp_weights(theta: np.ndarray, sin_t: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights of q0 and q1 at fraction w of an arc of angle theta (sin_t = sin(theta), given precomputed)."""
    small = sin_t < 1e-9  # nearly identical rotations: the linear blend is exact to rounding
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.sin((1.0 - w) * theta) / sin_t
        b = np.sin(w * theta) / sin_t
    a[small] = 1.0 - w[small]
    b[small] = w[small]
    return a, b


@dataclass(frozen=True)
class Interpolated:
    """Result of interpolating a trajectory: rows where ``valid`` is False hold NaN."""

    q: np.ndarray          # (M, 4) world_from_device
    centre: np.ndarray     # (M, 3) device centre in the world
    valid: np.ndarray      # (M,) bool
    interval: np.ndarray   # (M,) length of the bracketing interval (0 at an exact sample), NaN if invalid
    reason: np.ndarray     # (M,) 0 ok, 1 before start, 2 after end, 3 gap too long


OK, BEFORE_START, AFTER_END, GAP_TOO_LONG = 0, 1, 2, 3
_CHUNK = 1 << 15  # queries per block: keeps temporaries in cache and reuses their memory


def interpolate_trajectory(times: np.ndarray, q_world_from_dev: np.ndarray, centres: np.ndarray,
                           query: np.ndarray, max_gap: float | None = None) -> Interpolated:
    """World_from_device poses at query times: slerp on rotation, linear on the device centre.

    ``times`` must be strictly increasing. Queries outside [times[0], times[-1]] are refused (never
    extrapolated), and so are queries inside an interval longer than ``max_gap`` (same unit as times),
    unless they hit a sample exactly. Work is done in blocks of queries, each block vectorised.
    """
    times = np.asarray(times, dtype=np.float64)
    query = np.asarray(query, dtype=np.float64).reshape(-1)
    q_all, c_all = _q(q_world_from_dev), _v(centres)
    if len(times) < 1 or len(times) != len(q_all) or len(times) != len(c_all):
        raise ValueError("times, rotations and centres must have the same non-zero length")
    if np.any(np.diff(times) <= 0):
        raise ValueError("trajectory times must be strictly increasing")
    q_all = quat_normalize(q_all)
    m = len(query)
    if len(times) == 1:  # a single sample: only an exact hit is a pose, everything else extrapolation
        reason = np.where(query == times[0], OK, np.where(query > times[0], AFTER_END, BEFORE_START))
        ok = (reason == OK)[:, None]
        return Interpolated(q=np.where(ok, q_all, np.nan), centre=np.where(ok, c_all, np.nan), valid=ok[:, 0],
                            interval=np.where(ok[:, 0], 0.0, np.nan), reason=reason.astype(np.int8))
    table = _interval_table(times, q_all, c_all)
    q_out, c_out = np.empty((m, 4)), np.empty((m, 3))
    interval, reason = np.empty(m), np.zeros(m, dtype=np.int8)
    for s in range(0, m, _CHUNK):
        sl = slice(s, s + _CHUNK)
        _interp_block(times, table, query[sl], max_gap, q_out[sl], c_out[sl], interval[sl], reason[sl])
    return Interpolated(q=q_out, centre=c_out, valid=reason == OK, interval=interval, reason=reason)


# Columns of the per-interval table: everything about interval i that does not depend on the query.
_Q0, _Q1, _TH, _SIN, _C0, _C1, _T0, _SPAN = (slice(0, 4), slice(4, 8), 8, 9, slice(10, 13), slice(13, 16), 16, 17)


def _interval_table(times: np.ndarray, q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Per trajectory interval: q0, q1 (sign-aligned to q0), angle, sin(angle), c0, c1, t0, span.

    Computed once per interval (not per query), so a query only gathers one row and blends.
    """
    q0, q1 = q[:-1], q[1:]
    dot = np.einsum("ij,ij->i", q0, q1)
    sign = np.where(dot < 0, -1.0, 1.0)
    theta = np.arccos(np.minimum(dot * sign, 1.0))
    table = np.empty((len(q0), 18))
    table[:, _Q0], table[:, _Q1] = q0, q1 * sign[:, None]
    table[:, _TH], table[:, _SIN] = theta, np.sin(theta)
    table[:, _C0], table[:, _C1] = c[:-1], c[1:]
    table[:, _T0], table[:, _SPAN] = times[:-1], np.diff(times)
    return table


def _interp_block(times: np.ndarray, table: np.ndarray, query: np.ndarray, max_gap: float | None,
                  q_out: np.ndarray, c_out: np.ndarray, interval: np.ndarray, reason: np.ndarray) -> None:
    reason[query < times[0]] = BEFORE_START
    reason[query > times[-1]] = AFTER_END
    reason[~np.isfinite(query)] = BEFORE_START
    i0 = np.searchsorted(times, query, side="right") - 1
    np.clip(i0, 0, len(times) - 2, out=i0)
    row = np.take(table, i0, axis=0)
    span = row[:, _SPAN]
    w = np.clip((query - row[:, _T0]) / span, 0.0, 1.0)
    at0, at1 = w == 0.0, w == 1.0
    at_sample = at0 | at1
    np.copyto(interval, np.where(at_sample, 0.0, span))
    if max_gap is not None:
        reason[(reason == OK) & ~at_sample & (span > max_gap)] = GAP_TOO_LONG
    a, b = _slerp_weights(row[:, _TH], row[:, _SIN], w)
    np.multiply(row[:, _Q0], a[:, None], out=q_out)
    q_out += row[:, _Q1] * b[:, None]
    q_out /= np.sqrt(np.einsum("ij,ij->i", q_out, q_out))[:, None]
    q_out[at0] = row[at0, _Q0]
    q_out[at1] = row[at1, _Q1]
    q_out[:] = quat_canonical(q_out)
    c0 = row[:, _C0]
    np.subtract(row[:, _C1], c0, out=c_out)
    c_out *= w[:, None]
    c_out += c0
    c_out[at1] = row[at1, _C1]
    bad = reason != OK
    q_out[bad] = np.nan
    c_out[bad] = np.nan
    interval[bad] = np.nan
