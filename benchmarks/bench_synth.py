"""Synthetic capture and demo: how long `lsi synth` and `lsi demo` take, and how synth scales.

1. Default capture (80 locations x 6 cameras, 320x240): the whole ``synthesize`` call against its peer in
   the same run, open3d's bare ``cast_rays`` of exactly the same rays (the floor no renderer can beat):
   the ratio says what scene building, shading, JPEG encoding and the files cost on top of ray casting.
2. The whole default demo (synth -> two conversions -> two splits -> two validations with HTML reports),
   in-process through ``lsi_tools.cli.main``; the target is under 180 s on 2 cores.
3. Scaling: synth at N and 4N locations (per-location time ratio; 1.0 = linear) and the peak resident
   memory; ``--scale 1000`` runs 1,000 locations for real instead of extrapolating.

Run: .venv/bin/python benchmarks/bench_synth.py [--scale N]
Small mode (``LSI_BENCH_SMALL=1`` or ``--small``): 8 locations at 64x48, scaling at 4 and 16, no demo
(bench_demo.py's small mode runs it).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import ratio
from _timing import small as small_mode

from lsi_tools.cli import main
from lsi_tools.core.geometry import compose
from lsi_tools.synth import synthesize
from lsi_tools.synth.path import drive
from lsi_tools.synth.render import Renderer, camera_rays
from lsi_tools.synth.rig import make_rig
from lsi_tools.synth.scene import build_scene


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def bare_cast(n: int, width: int, height: int, seed: int = 0) -> float:
    """Seconds open3d needs to cast the rays of the same capture (rays built outside the timing)."""
    renderer = Renderer(build_scene(seed))
    rig = make_rig(width, height)
    drv = drive(n, np.random.default_rng([seed, 1]))
    c = len(rig.cameras)
    q, t = compose(np.repeat(drv.q_world_from_rig, c, axis=0), np.repeat(drv.t_world_from_rig, c, axis=0),
                   np.tile(rig.q_rig_from_cam, (n, 1)), np.tile(rig.t_rig_from_cam, (n, 1)))
    total = 0.0
    for loc in range(n):
        rays = camera_rays(q[loc * c:(loc + 1) * c], t[loc * c:(loc + 1) * c], rig.params, width, height)
        dt, _ = timed(lambda rays=rays: renderer.cast(rays))
        total += dt
    return total


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main_bench() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=int, default=0, help="also run synth at this many locations")
    args = ap.parse_args()
    tiny = small_mode()
    n, size = (8, (64, 48)) if tiny else (80, (320, 240))
    with tempfile.TemporaryDirectory() as tmp:
        tmp_p = Path(tmp)
        t_synth, _ = timed(lambda: synthesize(tmp_p / "cap", locations=n, image_size=size))
        t_cast = bare_cast(n, *size)
        print(f"1. synth {n} locations ({n * 6} images {size[0]}x{size[1]}): {t_synth:.1f} s "
              f"({t_synth / (n * 6) * 1000:.0f} ms/image); bare open3d cast of the same rays {t_cast:.1f} s; "
              f"ratio synth/cast {t_synth / t_cast:.1f}x")
        ratio("synth / bare cast", t_synth / t_cast)

        if not tiny:
            sink = io.StringIO()
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                t_demo, rc = timed(lambda: main(["demo", str(tmp_p / "demo")]))
            print(f"2. lsi demo (defaults): {t_demo:.1f} s, exit {rc}; target < 180 s: "
                  f"{'met' if t_demo < 180 and rc == 0 else 'NOT met'} ({t_demo / 180:.2f} of the budget)")

        small = 4 if tiny else 40
        t_a, _ = timed(lambda: synthesize(tmp_p / "s1", locations=small, image_size=size))
        t_b, _ = timed(lambda: synthesize(tmp_p / "s4", locations=4 * small, image_size=size))
        per_a, per_b = t_a / small, t_b / (4 * small)
        print(f"3. synth {small} locations {t_a:.1f} s, {4 * small} locations {t_b:.1f} s; per-location ratio "
              f"{per_b / per_a:.2f} (1.0 = linear); extrapolated 1000 locations: {1000 * per_b / 60:.1f} min; "
              f"peak RSS so far {peak_rss_mb():.0f} MB")
        if args.scale:
            t_s, res = timed(lambda: synthesize(tmp_p / "big", locations=args.scale, image_size=size))
            files = sum(1 for _ in (tmp_p / "big" / "images").rglob("*.jpg"))
            print(f"   synth {args.scale} locations: {t_s:.1f} s ({t_s / args.scale * 1000:.0f} ms/location), "
                  f"{files} images; peak RSS {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main_bench()
