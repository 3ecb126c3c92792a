"""The fuzz targets: for each parser, a valid input tree, the file in it to mutate, and the command that reads it.

``Target.build(root)`` writes the valid tree under ``root`` and returns the command line (a list of strings;
``OUT`` stands for a fresh output folder). Every tree is small (a few poses) so one run costs milliseconds.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cambridge_fakes import tiny_scene as cambridge_scene
from kit import lsi, write_jpeg
from navvis_fakes import tiny_release
from rig_fakes import S, camera, kalibr_cam, kalibr_camchain, two_sample_capture, write_georef, write_lsi_rig
from sevenscenes_fakes import tiny_scene as sevenscenes_scene

OUT = "<OUT>"
SCAN = "2020-01-01_10.00.00"
IMAGES = [(0.0, "cam0", "cam0/a.jpg"), (0.5, "cam0", "cam0/b.jpg"), (1.0, "cam0", "cam0/c.jpg")]


@dataclass(frozen=True)
class Target:
    name: str       # the parser, as the report counts it
    command: str    # the lsi command that runs it
    file: str       # the file to mutate, relative to the tree root
    build: Callable[[Path], list[str]]


def _navvis(root: Path) -> list[str]:
    tiny_release(root / "src", SCAN)
    for split, locs in (("train", (0, 1)), ("test", (2,))):
        (root / "src" / f"tum-lsi_{split}.txt").write_text(
            "".join(f"{SCAN}/{loc:05d}-cam{k}.jpg\n" for loc in locs for k in range(2)))
    return ["convert", "navvis-indoor", str(root / "src"), OUT, "--images", "none", "-q"]


def _cambridge(root: Path) -> list[str]:
    cambridge_scene(root / "src", images=True)
    return ["convert", "cambridge", str(root / "src"), OUT, "--images", "none", "-q"]


def _sevenscenes(root: Path) -> list[str]:
    sevenscenes_scene(root / "src")
    return ["convert", "7scenes", str(root / "src"), OUT, "--images", "none", "-q"]


def _rig_args(paths: dict[str, Path], *extra: str) -> list[str]:
    return ["convert", "rig", "--rig", str(paths["rig"]), "--trajectory", str(paths["trajectory"]),
            "--images", str(paths["images"]), OUT, "--max-gap-ms", "5000", "--image-mode", "none", "-q", *extra]


def _rig(root: Path) -> list[str]:
    return _rig_args(two_sample_capture(root / "src", [camera("cam0"), camera("cam1", t=(0.0, 1.0, 0.0))],
                                        [*IMAGES, (0.5, "cam1", "cam1/b.jpg")]))


def _rig_json(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    paths["rig"] = write_lsi_rig(root / "src" / "rig.json", [camera("cam0"), camera("cam1", q=(S, 0, 0, S))])
    return _rig_args(paths)


def _kalibr(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    rigid = [[1.0, 0.0, 0.0, 0.1], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    paths["rig"] = kalibr_camchain(root / "src" / "camchain.yaml",
                                   {"cam0": kalibr_cam(), "cam1": kalibr_cam(t_cn_cnm1=rigid)})
    return _rig_args(paths)


def _colmap(root: Path) -> list[str]:
    imgs = [(0.0, "camera1", "rig1/camera1/a.jpg"), (0.5, "camera2", "rig1/camera2/a.jpg")]
    paths = two_sample_capture(root / "src", [camera("camera1")], imgs)
    doc = [{"cameras": [{"image_prefix": "rig1/camera1/", "ref_sensor": True},
                        {"image_prefix": "rig1/camera2/", "cam_from_rig_rotation": [S, 0.0, S, 0.0],
                         "cam_from_rig_translation": [0, 0, 1], "camera_model_name": "SIMPLE_PINHOLE",
                         "camera_params": [500, 320, 240]}]}]
    paths["rig"] = root / "src" / "rig_config.json"
    paths["rig"].write_text(json.dumps(doc, indent=2))
    return _rig_args(paths)


def _euroc(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    paths["trajectory"] = root / "src" / "data.csv"
    paths["trajectory"].write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n"
        "0,0.0,0.0,0.0,1.0,0.0,0.0,0.0\n500000000,1.0,0.0,0.0,1.0,0.0,0.0,0.0\n"
        f"1000000000,2.0,0.0,0.0,{S!r},0.0,0.0,{S!r}\n")
    return _rig_args(paths)


def _kapture(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    paths["trajectory"] = root / "src" / "trajectories.txt"
    paths["trajectory"].write_text("# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                                   "0, rig, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0\n"
                                   f"1000000, rig, {S!r}, 0.0, 0.0, {-S!r}, 0.0, 2.0, 0.0\n")
    return _rig_args(paths)


def _euroc_images(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    paths["images"] = root / "src" / "mav0" / "cam0" / "data.csv"
    paths["images"].parent.mkdir(parents=True)
    paths["images"].write_text("#timestamp [ns],filename\n0,a.png\n500000000,b.png\n1000000000,c.png\n")
    return _rig_args(paths)


def _georef(root: Path) -> list[str]:
    paths = two_sample_capture(root / "src", [camera("cam0")], IMAGES)
    g = write_georef(root / "src" / "georef.yaml", {
        "crs": "EPSG:32632", "vertical_datum": "ellipsoid",
        "crs_from_world": {"scale": 1.0, "q_wxyz": [S, 0, 0, S], "t": [690000.0, 5330000.0, 500.0]}})
    return _rig_args(paths, "--georef", str(g))


def _csv(root: Path) -> list[str]:
    src = root / "src"
    write_jpeg(src / "seq1" / "a.jpg", 64, 48)
    (src / "poses.csv").write_text("# exported by hand\nimage, qw, qx, qy, qz, cx, cy, cz\n"
                                   "seq1/a.jpg, 1.0, 0.0, 0.0, 0.0, 1.5, -2.0, 0.25\n"
                                   f"seq1/b.jpg, {S!r}, 0.0, 0.0, {S!r}, 3.0, 4.0, 5.0\n")
    return ["convert", "csv", str(src / "poses.csv"), OUT, "--rotation", "world_from_cam", "--images", "none", "-q"]


def _dataset(root: Path) -> list[str]:
    """A converted Cambridge scene with copied images and an official split: what validate reads."""
    cambridge_scene(root / "src", images=True)
    ds = root / "ds"
    for args in (["convert", "cambridge", root / "src", ds, "--images", "copy", "-q"],
                 ["split", ds, "--name", "official", "--mode", "official", "-q"]):
        res = lsi(*args)
        assert res.code == 0, res.err
    shutil.rmtree(root / "src")  # the copies in ds/images are what validate reads
    return ["validate", str(ds), "--split", "official", "-q"]


def _jpeg_dataset(root: Path) -> list[str]:
    _csv(root)
    res = lsi("convert", "csv", root / "src" / "poses.csv", root / "ds", "--rotation", "world_from_cam",
              "--images", "copy", "-q")
    assert res.code == 0, res.err
    shutil.rmtree(root / "src")
    return ["validate", str(root / "ds"), "-q"]


TARGETS = [
    Target("NavVis poses XML", "convert navvis-indoor", f"src/poses/{SCAN}_poses.xml", _navvis),
    Target("NavVis geo-reference.xml", "convert navvis-indoor", "src/geo-reference.xml", _navvis),
    Target("NavVis split list", "convert navvis-indoor", "src/tum-lsi_train.txt", _navvis),
    Target("Cambridge dataset_*.txt", "convert cambridge", "src/KingsCollege/dataset_train.txt", _cambridge),
    Target("Cambridge NVM", "convert cambridge", "src/KingsCollege/reconstruction.nvm", _cambridge),
    Target("PNG header (convert)", "convert cambridge", "src/KingsCollege/seq1/frame00001.png", _cambridge),
    Target("7-Scenes pose.txt", "convert 7scenes", "src/chess/seq-01/frame-000000.pose.txt", _sevenscenes),
    Target("7-Scenes split file", "convert 7scenes", "src/chess/TrainSplit.txt", _sevenscenes),
    Target("rig lsi yaml", "convert rig", "src/rig.yaml", _rig),
    Target("rig lsi json", "convert rig", "src/rig.json", _rig_json),
    Target("Kalibr camchain", "convert rig", "src/camchain.yaml", _kalibr),
    Target("COLMAP rig_config.json", "convert rig", "src/rig_config.json", _colmap),
    Target("TUM trajectory", "convert rig", "src/trajectory.txt", _rig),
    Target("EuRoC trajectory", "convert rig", "src/data.csv", _euroc),
    Target("kapture trajectory", "convert rig", "src/trajectories.txt", _kapture),
    Target("image list", "convert rig", "src/images.txt", _rig),
    Target("EuRoC image list", "convert rig", "src/mav0/cam0/data.csv", _euroc_images),
    Target("georef yaml", "convert rig", "src/georef.yaml", _georef),
    Target("pose CSV", "convert csv", "src/poses.csv", _csv),
    Target("JPEG header (convert)", "convert csv", "src/seq1/a.jpg", _csv),
    Target("dataset.json", "validate", "ds/dataset.json", _dataset),
    Target("frames.parquet", "validate", "ds/frames.parquet", _dataset),
    Target("split parquet", "validate", "ds/splits/official.parquet", _dataset),
    Target("PNG header (validate)", "validate", "ds/images/KingsCollege/seq1/frame00001.png", _dataset),
    Target("JPEG header (validate)", "validate", "ds/images/csv/seq1/a.jpg", _jpeg_dataset),
]

assert len({t.name for t in TARGETS}) == len(TARGETS)
