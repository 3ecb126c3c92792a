"""``synthesize``: build the floor, drive the trolley, render every image and write one capture folder.

Layout of DEST (one scan; world frame = SLAM frame = scan frame = NavVis root frame, because
geo-reference.xml gives the scan an identity root_from_scan)::

    images/<scan>/<loc>-cam<k>.jpg        stored sideways (landscape), JPEG quality 90
    poses/<scan>_poses.xml                scan_from_cam (camera centre, quaternion w x y z)
    geo-reference.xml                     made-up tmerc origin, angle in radians, <z> height offset
    tum-lsi_train.txt, tum-lsi_test.txt   official-style split (cam0..cam4; every 5th location is test)
    rig.yaml, trajectory.txt, images.txt, georef.yaml     the same capture as a rig capture
    ground_truth.parquet                  the true pose of every image (GROUND_TRUTH_DOC)
    synth.json                            how it was made (seed, sizes, documentation)

Everything is a function of (locations, image size, seed): the same call writes the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools import __version__
from lsi_tools.core.atomic import atomic_dir
from lsi_tools.core.errors import LsiError, MissingExtraError
from lsi_tools.core.geo import Georef
from lsi_tools.core.geometry import Sim3, compose
from lsi_tools.synth import writers as wr
from lsi_tools.synth.path import drive, shot_times
from lsi_tools.synth.render import Renderer
from lsi_tools.synth.rig import make_rig
from lsi_tools.synth.scene import build_scene

PROJ = "+proj=tmerc +ellps=WGS84 +lat_0=48.1497 +lon_0=11.5679 +k=1 +x_0=0 +y_0=0 +units=m +no_defs"
ANGLE_RAD = -0.61          # [E, N] = Rz(angle) @ p_world[:2]: the floor is not aligned with grid north
Z_OFFSET_M = 519.0         # height = p_world.z + this ("height above ground" of a made-up site)
RIG_ID = "synth-trolley"
JPEG_QUALITY = 90
RENDER_THREADS = 3         # locations rendered at once: about 1.8x on 2 cores (benchmarks/RESULTS.md)
GROUND_TRUTH_DOC = (
    "One row per image. world_from_cam_q (w, x, y, z, w >= 0) and world_from_cam_t (camera centre, m) map "
    "OpenCV camera points into the world frame, which is the scan/SLAM frame and the NavVis root frame "
    "(identity root_from_scan). timestamp_s: image clock (as in images.txt); trajectory_time_s = "
    "timestamp_s + time_offset_ms / 1000, where trajectory.txt is looked up. fx fy cx cy: PINHOLE "
    "intrinsics of the stored (sideways) image. lat/lon WGS84 and geo_height (= z + <z> of "
    "geo-reference.xml) of the camera centre. upright_quarter_turns: np.rot90 k that makes the image "
    "upright (null for the ceiling camera). source_split: the official-style list the image is in.")


@dataclass(frozen=True)
class SynthResult:
    root: Path
    scan: str
    locations: int
    images: int
    image_size: tuple[int, int]


def scan_name(seed: int) -> str:
    """A NavVis scan id (YYYY-MM-DD_HH.MM.SS) that differs between seeds."""
    return f"2026-12-14_{10 + (seed // 3600) % 10:02d}.{(seed // 60) % 60:02d}.{seed % 60:02d}"


def _check(locations: int, width: int, height: int) -> None:
    if locations < 1:
        raise LsiError(f"--locations must be at least 1, got {locations}")
    if width <= height or height < 8:
        raise LsiError(f"image size {width}x{height}: images are stored sideways, so the width must exceed "
                       "the height (e.g. 320x240), and the height must be at least 8")
    for mod, extra in (("trimesh", "3d"), ("open3d", "3d"), ("PIL", "3d")):
        try:
            __import__(mod)
        except ImportError:
            raise MissingExtraError(mod, extra) from None


def synthesize(dest: str | Path, locations: int = 80, image_size: tuple[int, int] = (320, 240), seed: int = 0,
               overwrite: bool = False, on_location: Callable[[int], None] | None = None) -> SynthResult:
    """Write the synthetic capture to ``dest`` (atomically: a temporary sibling renamed into place)."""
    dest = Path(dest)
    width, height = image_size
    _check(locations, width, height)
    with atomic_dir(dest, overwrite) as tmp:
        scan = _write_capture(tmp, locations, width, height, seed, on_location)
    return SynthResult(dest, scan, locations, locations * 6, (width, height))


def _render_all(root: Path, scan: str, renderer: Renderer, q: np.ndarray, t: np.ndarray, params: np.ndarray,
                width: int, height: int, n_cams: int, on_location: Callable[[int], None] | None) -> None:
    """Render and JPEG-encode location by location on a few threads: numpy's shading passes and Pillow's
    encoder release the GIL (open3d's ray cast holds it, so casts take turns). Each location's images depend
    only on its poses, so the files are the same bytes whatever the thread count; progress is reported in
    location order."""
    from PIL import Image

    img_dir = root / "images" / scan
    img_dir.mkdir(parents=True)

    def one(loc: int) -> None:
        sl = slice(loc * n_cams, (loc + 1) * n_cams)
        imgs, _ = renderer.render(q[sl], t[sl], params, width, height)
        for k, im in enumerate(imgs):
            Image.fromarray(im).save(img_dir / f"{loc:05d}-cam{k}.jpg", quality=JPEG_QUALITY)

    n = len(q) // n_cams
    pool = ThreadPoolExecutor(max_workers=RENDER_THREADS)
    try:
        pending = [pool.submit(one, loc) for loc in range(n)]
        for job in pending:
            job.result()
            if on_location is not None:
                on_location(1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # on an error, no thread writes after the caller's cleanup


def _write_capture(root: Path, n: int, width: int, height: int, seed: int,
                   on_location: Callable[[int], None] | None) -> str:
    scan = scan_name(seed)
    rng = np.random.default_rng([seed, 1])
    rig = make_rig(width, height)
    drv = drive(n, rng)
    c = len(rig.cameras)
    q_cam, t_cam = compose(np.repeat(drv.q_world_from_rig, c, axis=0), np.repeat(drv.t_world_from_rig, c, axis=0),
                           np.tile(rig.q_rig_from_cam, (n, 1)), np.tile(rig.t_rig_from_cam, (n, 1)))
    _render_all(root, scan, Renderer(build_scene(seed)), q_cam, t_cam, rig.params, width, height, c, on_location)

    loc = np.repeat(np.arange(n), c)
    cam_idx = np.tile(np.arange(c), n)
    ids = [f"{i:05d}-{rig.cameras[k]}" for i, k in zip(loc, cam_idx, strict=True)]
    image_ids = [f"{scan}/{i}" for i in ids]
    ceiling = np.array(rig.is_ceiling)[cam_idx]
    split = [None if ce else ("test" if i % 5 == 2 else "train") for i, ce in zip(loc, ceiling, strict=True)]
    wr.write_navvis_poses(root / "poses" / f"{scan}_poses.xml", ids, q_cam, t_cam)
    wr.write_navvis_georeference(root / "geo-reference.xml", PROJ, ANGLE_RAD, Z_OFFSET_M, scan)
    wr.write_split_lists(root, image_ids, split)

    traj_time = shot_times(drv.stop_start, c).reshape(-1)
    offsets = np.tile(np.array(rig.time_offset_ms), n)
    image_time = traj_time - offsets / 1000.0
    rel = [f"images/{i}.jpg" for i in image_ids]
    wr.write_rig_yaml(root / "rig.yaml", rig, RIG_ID)
    wr.write_trajectory(root / "trajectory.txt", drv.traj_time, drv.traj_q, drv.traj_t)
    wr.write_image_list(root / "images.txt", image_time, [rig.cameras[k] for k in cam_idx], rel)
    q_crs = np.array([np.cos(ANGLE_RAD / 2), 0.0, 0.0, np.sin(ANGLE_RAD / 2)])
    t_crs = np.array([0.0, 0.0, Z_OFFSET_M])
    wr.write_georef_yaml(root / "georef.yaml", PROJ, q_crs, t_crs)

    lat, lon, h = Georef(PROJ, Sim3(1.0, q_crs, t_crs)).wgs84(t_cam)
    fx, fy, cx, cy = rig.params
    cols = {
        "image_id": image_ids, "scan": [scan] * len(ids), "location_id": [f"{scan}/{i:05d}" for i in loc],
        "camera_id": [rig.cameras[k] for k in cam_idx], "image_path": rel,
        "timestamp_s": image_time, "trajectory_time_s": traj_time,
        "world_from_cam_q": q_cam, "world_from_cam_t": t_cam,
        "width": np.full(len(ids), width, np.int32), "height": np.full(len(ids), height, np.int32),
        "fx": np.full(len(ids), fx), "fy": np.full(len(ids), fy),
        "cx": np.full(len(ids), cx), "cy": np.full(len(ids), cy),
        "lat": lat, "lon": lon, "geo_height": h, "is_ceiling": ceiling,
        "upright_quarter_turns": [None if ce else 1 for ce in ceiling], "source_split": split,
    }
    wr.write_ground_truth(root / "ground_truth.parquet", cols, {"doc": GROUND_TRUTH_DOC, "scan": scan})
    _write_info(root, scan, n, width, height, seed)
    return scan


def _write_info(root: Path, scan: str, n: int, width: int, height: int, seed: int) -> None:
    info = {
        "generator": "lsi_tools.synth", "tool_version": __version__, "seed": seed, "locations": n,
        "images": n * 6, "image_size": [width, height], "scan": scan, "rig_id": RIG_ID,
        "world_frame": "scan frame = SLAM frame = NavVis root frame (identity root_from_scan); metres, z up, "
                       "floor at z = 0",
        "georef": {"crs": PROJ, "angle_rad": ANGLE_RAD, "z_offset_m": Z_OFFSET_M},
        "ground_truth": GROUND_TRUTH_DOC,
        "convert": {"navvis-indoor": "lsi convert navvis-indoor DEST OUT",
                    "rig": "lsi convert rig --rig DEST/rig.yaml --trajectory DEST/trajectory.txt "
                           "--images DEST/images.txt OUT"},
    }
    (root / "synth.json").write_text(json.dumps(info, indent=2) + "\n")
