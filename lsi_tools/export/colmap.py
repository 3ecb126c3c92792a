"""``colmap``: a ``pycolmap.Reconstruction`` with the dataset's rigs, written by pycolmap itself, one per split
group (a named split's labels, else ``source_split``, else one group ``all``) as ``DEST/<group>/``:

- ``cameras.txt rigs.txt frames.txt images.txt points3D.txt`` (COLMAP >= 3.12 text model) and the same model
  in binary under ``bin/``; ``database.db`` with the same cameras, rigs, frames and images (ids equal), so
  COLMAP or hloc feature extraction and matching start from it and ``transcribe_image_ids_to_database`` agrees;
- ``rigs.json``: how many rigs, frames and images, and how many capture locations had to be split into
  one frame per image because the rig did not reproduce their poses (see ``lsi_tools.export.rigs``);
- ``images/<NAME>`` links to the dataset's images when it has them.

One ``Rig`` per multi-camera sequence with every camera as a sensor and its ``sensor_from_rig``; one ``Frame``
per capture location with ``rig_from_world``; each image's ``cam_from_world`` = ``sensor_from_rig @
rig_from_world`` is the dataset's pose. Single-camera datasets (Cambridge, 7-Scenes) get COLMAP's trivial
rigs: one per camera, one frame per image. COLMAP needs intrinsics: rows without them are refused (the NavVis
release publishes none). Needs the ``[colmap]`` extra (pycolmap).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, MissingExtraError
from lsi_tools.core.geometry import invert
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array
from lsi_tools.export.common import intrinsics, link_image
from lsi_tools.export.rigs import RigModel, rig_model


def _rigid(pycolmap: Any, q_wxyz: np.ndarray, t: np.ndarray) -> Any:
    """pycolmap.Rigid3d of a (w, x, y, z) quaternion: pycolmap's Python API takes [x, y, z, w]."""
    w, x, y, z = (float(v) for v in q_wxyz)
    return pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([x, y, z, w])), np.asarray(t, dtype=np.float64))


def build_reconstruction(m: RigModel, names: list[str]) -> Any:
    """The pycolmap.Reconstruction of a rig model; ``names`` per exported row. Ids count from 1."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    for i, (_, cid, (model, w, h, params)) in enumerate(m.cameras):
        try:
            cam = pycolmap.Camera(camera_id=i + 1, model=model, width=w, height=h,
                                  params=np.array(params, dtype=np.float64))
            valid = cam.verify_params()
        except (RuntimeError, ValueError, TypeError):
            valid = False
        if not valid:
            raise LsiError(f"cannot export to colmap: camera {cid!r} has model {model!r} with {len(params)} "
                           "parameters, which COLMAP does not accept (lsi validate names the problem)")
        rec.add_camera(cam)
    for r in range(len(m.rigs)):
        rig = pycolmap.Rig(rig_id=r + 1)
        ref = int(m.ref_camera[r])
        rig.add_ref_sensor(rec.cameras[ref + 1].sensor_id)
        for c in np.flatnonzero(m.rig_of_camera == r):
            if c != ref:
                rig.add_sensor(rec.cameras[int(c) + 1].sensor_id,
                               _rigid(pycolmap, m.cam_from_rig_q[c], m.cam_from_rig_t[c]))
        rec.add_rig(rig)
    q_rw, t_rw = invert(m.world_from_rig_q, m.world_from_rig_t)
    frames = []
    for k in range(len(m.frame_rig)):
        fr = pycolmap.Frame(frame_id=k + 1, rig_id=int(m.frame_rig[k]) + 1)
        fr.rig_from_world = _rigid(pycolmap, q_rw[k], t_rw[k])
        frames.append(fr)
    for row, (fk, ck) in enumerate(zip(m.frame_of_row, m.camera_of_row, strict=True)):
        frames[fk].add_data_id(pycolmap.data_t(sensor_id=rec.cameras[int(ck) + 1].sensor_id, id=row + 1))
    for fr in frames:
        rec.add_frame(fr)
    for row, (fk, ck) in enumerate(zip(m.frame_of_row, m.camera_of_row, strict=True)):
        im = pycolmap.Image(name=names[row], camera_id=int(ck) + 1, image_id=row + 1)
        im.frame_id = int(fk) + 1
        rec.add_image(im)
    for k in range(len(frames)):
        rec.register_frame(k + 1)
    return rec


def write_database(rec: Any, path: Path) -> None:
    """A COLMAP database with the reconstruction's cameras, rigs, frames and images under the same ids."""
    import pycolmap

    db = pycolmap.Database.open(str(path))
    try:
        with pycolmap.DatabaseTransaction(db):  # one commit, not one per row (20x faster at 10k images)
            for cam in rec.cameras.values():
                db.write_camera(cam, use_camera_id=True)
            for rig in rec.rigs.values():
                db.write_rig(rig, use_rig_id=True)
            for fr in rec.frames.values():
                db.write_frame(fr, use_frame_id=True)
            for im in rec.images.values():  # a plain copy: writing the model's own image object (which
                # points into the reconstruction) costs 100x more
                db.write_image(pycolmap.Image(name=im.name, camera_id=im.camera_id, image_id=im.image_id),
                               use_image_id=True)
    finally:
        db.close()


def _read_back(pycolmap: Any, rec: Any, model: Path) -> None:
    """COLMAP's writers do not check their streams: a disk that fills up mid-file leaves it cut short without
    an error. Reading the model back and counting is the check (milliseconds for thousands of images)."""
    try:
        back = pycolmap.Reconstruction(str(model))
        same = (back.num_cameras(), back.num_images(), back.num_frames()) == (
            rec.num_cameras(), rec.num_images(), rec.num_frames())
    except (RuntimeError, ValueError):
        same = False  # pycolmap's parse error quotes its C++ source: of no use to the user
    if not same:
        raise RuntimeError(f"the model in {model} was cut short while being written (is the disk full?)")


def write_colmap(ds: Dataset, out: Path, rows: np.ndarray, names: list[str], tol_m: float = 1e-6,
                 tol_deg: float = 1e-4) -> list[Path]:
    try:
        import pycolmap
    except ImportError:
        raise MissingExtraError("pycolmap", "colmap") from None
    m = rig_model(ds, rows, intrinsics(ds, rows, "colmap", need_params=True), tol_m, tol_deg)
    rec = build_reconstruction(m, [names[r] for r in rows])
    (out / "bin").mkdir(parents=True)
    level = pycolmap.logging.minloglevel
    # the library never prints: COLMAP logs its retries and failures (a full disk) on stderr, and the failure
    # reaches the user as one line anyway
    pycolmap.logging.minloglevel = 3
    try:
        rec.write_text(str(out))
        rec.write_binary(str(out / "bin"))
        for model in (out, out / "bin"):
            _read_back(pycolmap, rec, model)
        write_database(rec, out / "database.db")
    finally:
        pycolmap.logging.minloglevel = level
    (out / "rigs.json").write_text(json.dumps({**m.summary(), "tolerance_m": tol_m, "tolerance_deg": tol_deg},
                                              indent=1) + "\n")
    paths = column_array(ds.frames, "image_path")
    for r in rows:
        link_image(ds, paths[r], out / "images" / names[r])
    text = [out / f"{n}.txt" for n in ("cameras", "rigs", "frames", "images", "points3D")]
    return [*text, *(out / "bin" / f"{n}.bin" for n in ("cameras", "rigs", "frames", "images", "points3D")),
            out / "database.db", out / "rigs.json"]
