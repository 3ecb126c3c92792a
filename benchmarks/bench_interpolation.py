"""Trajectory interpolation: lsi_tools' vectorised slerp/lerp vs a per-pose Python loop doing the same work.

1,000,000 query timestamps against a 100,000-pose trajectory. The loop runs on a subset (it would take
minutes on all of them) and is compared per query; both give the same numbers on that subset.
Each side is timed as the best of 3 runs.
Run: .venv/bin/python benchmarks/bench_interpolation.py
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from _timing import best_of, ratio, small

from lsi_tools.core.geometry import quat_normalize
from lsi_tools.core.interpolate import interpolate_trajectory


def loop_interpolate(times, q, c, query):
    """The obvious per-query implementation: bisect, then slerp and lerp with the math module."""
    out_q, out_c = [], []
    tl = times.tolist()
    ql, cl = q.tolist(), c.tolist()
    for s in query.tolist():
        i = min(max(bisect.bisect_right(tl, s) - 1, 0), len(tl) - 2)
        w = (s - tl[i]) / (tl[i + 1] - tl[i])
        a, b = ql[i], ql[i + 1]
        dot = sum(x * y for x, y in zip(a, b, strict=True))
        if dot < 0:
            b, dot = [-x for x in b], -dot
        theta = math.acos(min(dot, 1.0))
        st = math.sin(theta)
        if st < 1e-9:
            wa, wb = 1 - w, w
        else:
            wa, wb = math.sin((1 - w) * theta) / st, math.sin(w * theta) / st
        r = [wa * x + wb * y for x, y in zip(a, b, strict=True)]
        n = math.sqrt(sum(x * x for x in r))
        r = [x / n for x in r]
        if r[0] < 0:
            r = [-x for x in r]
        out_q.append(r)
        out_c.append([ca + w * (cb - ca) for ca, cb in zip(cl[i], cl[i + 1], strict=True)])
    return np.array(out_q), np.array(out_c)


def main() -> None:
    rng = np.random.default_rng(0)
    n_traj, n_query, n_loop = (2_000, 20_000, 2_000) if small() else (100_000, 1_000_000, 100_000)
    times = np.cumsum(rng.uniform(0.004, 0.006, n_traj))
    q = quat_normalize(np.cumsum(rng.normal(scale=0.01, size=(n_traj, 4)), axis=0) + [1, 0, 0, 0])
    c = np.cumsum(rng.normal(scale=0.01, size=(n_traj, 3)), axis=0)
    query = np.sort(rng.uniform(times[0], times[-1], n_query))

    t_vec, res = best_of(3, lambda: interpolate_trajectory(times, q, c, query))
    sub = query[:: n_query // n_loop]
    t_loop, (lq, lc) = best_of(3, lambda: loop_interpolate(times, q, c, sub))
    vq, vc = res.q[:: n_query // n_loop], res.centre[:: n_query // n_loop]
    dq, dc = np.abs(vq - lq).max(), np.abs(vc - lc).max()

    per_vec = t_vec / n_query
    per_loop = t_loop / len(sub)
    print(f"vectorised: {n_query:,} queries in {t_vec:.3f} s ({per_vec * 1e9:.0f} ns/query)")
    print(f"python loop: {len(sub):,} queries in {t_loop:.3f} s ({per_loop * 1e9:.0f} ns/query)")
    ratio("loop / vectorised (speed-up)", per_loop / per_vec)
    print(f"max |difference| quaternion {dq:.1e}, centre {dc:.1e}")


if __name__ == "__main__":
    main()
