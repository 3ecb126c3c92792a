"""The structure-based baseline: SIFT, a model triangulated from the training images' known poses, and one
absolute pose (RANSAC + refinement) per test image, all with pycolmap (the ``[colmap]`` extra).

Steps, and what each may look at:
1. SIFT on every training and test image (``features.extract``; cached in ``work_dir`` across splits);
2. training pairs from the TRAINING poses: for each training image its ``train_pairs_per_image`` nearest
   training images by centre among those whose optical axes differ by less than ``max_axis_deg``; their
   matches are kept where they fit the epipolar geometry of the known poses (Sampson error <= 2 px);
3. ``pycolmap.triangulate_points`` with those poses held fixed (COLMAP's point triangulator);
4. query pairs from image retrieval only: the ``query_pairs`` training images most similar to the test
   image by global features (the caller's, else a bag of visual words of the SIFT descriptors); the query's
   matches to their triangulated keypoints give 2D-3D matches for ``pycolmap.estimate_and_refine_absolute_pose``.
   A test image is localised (``ok``) when the pose has at least ``min_inliers`` inliers.
Test poses are never read: the frame table's test rows only give the image, its camera and its intrinsics.

Poses: the frame table stores world_from_cam (q wxyz, t = camera centre); COLMAP stores cam_from_world and
its Python API takes quaternions as (x, y, z, w).
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lsi_tools.core.checked import open_dataset, open_split, select_split
from lsi_tools.core.errors import LsiError, MissingExtraError
from lsi_tools.core.geometry import invert, optical_axis, quat_canonical, quat_to_matrix
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.localize.features import SIFT_DEFAULTS, Features, bow_vectors, extract, match_many, top_k

Intrinsics = tuple[str, int, int, Sequence[float]]  # COLMAP model name, width, height, params
EPIPOLAR_PX = 2.0  # largest Sampson error (pixels) of a training match under the known poses


def _cameras(frames: pa.Table, rows: np.ndarray, override: Mapping[str, Intrinsics] | None, where: Path
             ) -> tuple[list[Any], np.ndarray]:
    """One pycolmap camera per distinct (camera_id, intrinsics) and each row's index into that list."""
    import pycolmap

    cid = column_array(frames, "camera_id")
    model, w, h, params = (frames.column(c).to_pylist() for c in ("camera_model", "width", "height", "params"))
    index: dict[tuple, int] = {}
    cams: list[Any] = []
    of_row = np.empty(len(rows), dtype=np.int64)
    for k, r in enumerate(rows):
        intr: tuple | None = None
        if model[r] is not None and params[r] is not None and w[r] is not None and h[r] is not None:
            intr = (model[r], int(w[r]), int(h[r]), tuple(params[r]))
        elif override is not None and cid[r] in override:
            m, ww, hh, p = override[cid[r]]
            intr = (m, int(ww), int(hh), tuple(float(v) for v in p))
        if intr is None:
            raise LsiError(f"{where}: camera {cid[r]!r} has no intrinsics (camera_model, params, width, height "
                           "are null in frames.parquet): the structure baseline needs calibrated cameras")
        key = (cid[r], intr)
        if key not in index:
            cam = pycolmap.Camera(camera_id=len(cams) + 1, model=intr[0], width=intr[1], height=intr[2],
                                  params=np.array(intr[3], dtype=np.float64))
            if not cam.verify_params():
                raise LsiError(f"{where}: camera {cid[r]!r}: model {intr[0]!r} with {len(intr[3])} parameters "
                               "is not one COLMAP accepts")
            index[key] = len(cams)
            cams.append(cam)
        of_row[k] = index[key]
    return cams, of_row


def _image_names(frames: pa.Table, rows: np.ndarray, root: Path) -> list[str]:
    paths = column_array(frames, "image_path")
    ids = column_array(frames, "image_id")
    none = [int(r) for r in rows if paths[r] is None]
    if none:
        raise LsiError(f"{root}: {len(none)} of the split's {len(rows)} images have no image_path (e.g. "
                       f"{ids[none[0]]!r}; converted with --images none?): the structure baseline needs the images")
    missing = [str(paths[r]) for r in rows if not (root / str(paths[r])).is_file()]
    if missing:
        raise LsiError(f"{root}: {len(missing)} of the split's {len(rows)} image files are missing (e.g. "
                       f"{root / missing[0]}): the structure baseline needs the images")
    return [str(paths[r]) for r in rows]


def train_pairs(q: np.ndarray, t: np.ndarray, k: int, max_axis_deg: float = 60.0) -> np.ndarray:
    """(P, 2) index pairs i < j of training images: for each image its k nearest others by centre among those
    whose optical axes differ by less than ``max_axis_deg`` (known poses only)."""
    axis = optical_axis(q)
    d = np.linalg.norm(t[:, None, :] - t[None, :, :], axis=2)
    d[axis @ axis.T < np.cos(np.radians(max_axis_deg))] = np.inf
    np.fill_diagonal(d, np.inf)
    k = min(k, max(len(t) - 1, 0))
    near = np.argsort(d, axis=1, kind="stable")[:, :k]
    i = np.repeat(np.arange(len(t)), k)
    j = near.ravel()
    keep = np.isfinite(d[i, j])
    pairs = np.sort(np.stack([i[keep], j[keep]], axis=1), axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)


def _normalised(cam: Any, xy: np.ndarray) -> np.ndarray:
    return np.asarray(cam.cam_from_img(np.asarray(xy, dtype=np.float64)), dtype=np.float64)[:, :2]


def epipolar_inliers(x1: np.ndarray, x2: np.ndarray, r_cw1: np.ndarray, t_cw1: np.ndarray, r_cw2: np.ndarray,
                     t_cw2: np.ndarray, max_error: float) -> np.ndarray:
    """Mask of matches (normalised image coordinates, (K, 2) each) whose Sampson error under the essential
    matrix of the two known cam_from_world poses is at most ``max_error`` (normalised units)."""
    r = r_cw2 @ r_cw1.T
    tt = t_cw2 - r @ t_cw1
    e = np.array([[0, -tt[2], tt[1]], [tt[2], 0, -tt[0]], [-tt[1], tt[0], 0]]) @ r
    h1 = np.column_stack([x1, np.ones(len(x1))])
    h2 = np.column_stack([x2, np.ones(len(x2))])
    ex1, etx2 = h1 @ e.T, h2 @ e
    num = np.einsum("ij,ij->i", h2, ex1) ** 2
    den = ex1[:, 0] ** 2 + ex1[:, 1] ** 2 + etx2[:, 0] ** 2 + etx2[:, 1] ** 2
    return num <= max_error ** 2 * np.maximum(den, 1e-300)


def _rigid(pycolmap: Any, q_wxyz: np.ndarray, t: np.ndarray) -> Any:
    w, x, y, z = (float(v) for v in q_wxyz)
    return pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([x, y, z, w])), np.asarray(t, dtype=np.float64))


def _triangulate(root: Path, work: Path, names: list[str], cams: list[Any], cam_of: np.ndarray,
                 q_cw: np.ndarray, t_cw: np.ndarray, feats: Features, pairs: np.ndarray, seed: int
                 ) -> tuple[Any, list[np.ndarray], int]:
    """The triangulated model of the training images, each image's keypoint -> point3D id (-1: none), and the
    number of verified pairs."""
    import pycolmap

    from lsi_tools.export.colmap import write_database

    rec = pycolmap.Reconstruction()
    for cam in cams:
        rec.add_camera_with_trivial_rig(cam)
    for i, name in enumerate(names):
        im = pycolmap.Image(name=name, camera_id=int(cam_of[i]) + 1, image_id=i + 1)
        rec.add_image_with_trivial_frame(im, _rigid(pycolmap, q_cw[i], t_cw[i]))
    work.mkdir(parents=True, exist_ok=True)
    db_path = work / "train.db"
    db_path.unlink(missing_ok=True)
    write_database(rec, db_path)
    rot = quat_to_matrix(q_cw)
    norm = [_normalised(cams[cam_of[i]], feats.xy_of(i)) for i in range(len(names))]
    db = pycolmap.Database.open(str(db_path))
    verified = 0
    try:
        with pycolmap.DatabaseTransaction(db):
            for i in range(len(names)):
                db.write_keypoints(i + 1, feats.xy_of(i).astype(np.float32))
            found: dict[tuple[int, int], np.ndarray] = {}
            for i in np.unique(pairs[:, 0]):  # all pairs of image i in one product
                js = pairs[pairs[:, 0] == i, 1]
                for j, m in zip(js, match_many(feats.unit_of(i), [feats.unit_of(j) for j in js]), strict=True):
                    found[int(i), int(j)] = m
            for i, j in pairs:
                m = found[int(i), int(j)]
                f = 0.5 * (cams[cam_of[i]].mean_focal_length() + cams[cam_of[j]].mean_focal_length())
                m = m[epipolar_inliers(norm[i][m[:, 0]], norm[j][m[:, 1]], rot[i], t_cw[i], rot[j], t_cw[j],
                                       EPIPOLAR_PX / f)]
                if len(m) < 8:
                    continue
                tvg = pycolmap.TwoViewGeometry()
                tvg.config = int(pycolmap.TwoViewGeometryConfiguration.CALIBRATED)
                tvg.inlier_matches = m.astype(np.uint32)
                db.write_matches(int(i) + 1, int(j) + 1, m.astype(np.uint32))
                db.write_two_view_geometry(int(i) + 1, int(j) + 1, tvg)
                verified += 1
    finally:
        db.close()
    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = seed
    opts.triangulation.random_seed = seed
    opts.triangulation.ignore_two_view_tracks = False  # with ~300 keypoints per image, two-view tracks count
    opts.num_threads = 1  # deterministic: the same inputs give the same points
    out = work / "model"
    out.mkdir(parents=True, exist_ok=True)
    tri = pycolmap.triangulate_points(rec, str(db_path), str(root), str(out), options=opts)
    kp3d = [np.full(feats.count(i), -1, dtype=np.int64) for i in range(len(names))]
    for pid, p in tri.points3D.items():
        for el in p.track.elements:
            kp3d[el.image_id - 1][el.point2D_idx] = pid
    return tri, kp3d, verified


def _report(on_progress: Callable[[str], None] | None, text: str) -> None:
    if on_progress is not None:
        on_progress(text)


def structure_baseline(root: str | Path, split_name: str, work_dir: str | Path, *, train_pairs_per_image: int = 8,
                       max_axis_deg: float = 60.0, query_pairs: int = 16,
                       query_global: np.ndarray | None = None, train_global: np.ndarray | None = None,
                       intrinsics: Mapping[str, Intrinsics] | None = None, sift: Mapping[str, Any] | None = None,
                       min_inliers: int = 12, max_error_px: float = 8.0, seed: int = 0,
                       on_progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Localise the split's test images against a model triangulated from its training images.

    ``query_global`` (n_test, D) and ``train_global`` (n_train, D), rows in frame-table order of the test and
    train rows, are the caller's global features for retrieval (both or neither). ``intrinsics`` maps a
    camera_id to (model, width, height, params) for rows whose frame table has none. ``sift`` overrides
    ``features.SIFT_DEFAULTS``; its ``extractor`` "auto" is OpenCV's SIFT where cv2 is installed (3x cheaper,
    the same accuracy on the demo), else pycolmap's.

    Returns ``rows_train`` / ``rows_test`` (sorted frame-table rows, as ``core.checked.select_split``) and
    per test row: ``q`` (N, 4) world_from_cam wxyz (w >= 0) and ``t`` (N, 3), NaN where not localised,
    ``ok``, ``n_inliers``, ``n_matches`` (2D-3D candidates); the model's ``points_xyz`` (P, 3) float64 and
    ``points_rgb`` (P, 3) uint8; ``extractor`` used; ``counts``; ``seconds`` and ``cpu_seconds`` per stage.
    A dataset without intrinsics or without images raises LsiError naming which.
    """
    try:
        import pycolmap
    except ImportError:
        raise MissingExtraError("pycolmap", "colmap") from None
    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 2  # the library never prints: COLMAP's progress log (INFO) is silenced
    try:
        return _run(pycolmap, Path(root), split_name, Path(work_dir), train_pairs_per_image, max_axis_deg,
                    query_pairs, query_global, train_global, intrinsics, sift, min_inliers, max_error_px, seed,
                    on_progress)
    finally:
        pycolmap.logging.minloglevel = level


def _run(pycolmap: Any, root: Path, split_name: str, work: Path, train_pairs_per_image: int, max_axis_deg: float,
         query_pairs: int, query_global: np.ndarray | None, train_global: np.ndarray | None,
         intrinsics: Mapping[str, Intrinsics] | None, sift: Mapping[str, Any] | None, min_inliers: int,
         max_error_px: float, seed: int, on_progress: Callable[[str], None] | None) -> dict[str, Any]:
    clock = {"start": time.perf_counter(), "cpu": time.process_time()}
    ds = open_dataset(root)
    split_table, _ = open_split(ds, split_name)
    frames = ds.frames
    rows_tr, rows_te = select_split(frames, split_table, ["train"]), select_split(frames, split_table, ["test"])
    if not len(rows_tr) or not len(rows_te):
        raise LsiError(f"split {split_name!r} of {root} needs both 'train' and 'test' images")
    if (query_global is None) != (train_global is None):
        raise LsiError("give both query_global and train_global, or neither")
    if query_global is not None and train_global is not None and (
            len(query_global) != len(rows_te) or len(train_global) != len(rows_tr)):
        raise LsiError(f"global features: {len(train_global)} train and {len(query_global)} test rows given, "
                       f"the split has {len(rows_tr)} and {len(rows_te)}")
    rows = np.concatenate([rows_tr, rows_te])
    cams, cam_of = _cameras(frames, rows, intrinsics, root)
    names = _image_names(frames, rows, root)
    work.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    cpu: dict[str, float] = {}

    def lap(stage: str) -> None:  # wall and this process's CPU time (the machine may be shared)
        now, now_cpu = time.perf_counter(), time.process_time()
        seconds[stage], cpu[stage] = round(now - clock["start"], 3), round(now_cpu - clock["cpu"], 3)
        clock["start"], clock["cpu"] = now, now_cpu

    _report(on_progress, f"SIFT on {len(rows)} images")
    sift_opts = {**SIFT_DEFAULTS, **(sift or {})}
    if sift_opts["extractor"] == "auto":
        sift_opts["extractor"] = "opencv" if importlib.util.find_spec("cv2") is not None else "colmap"
    extractor = str(sift_opts["extractor"])
    feats, fresh = extract(root, names, work / f"sift-{extractor}.npz", **sift_opts)
    lap("extract")
    n_tr = len(rows_tr)
    q_wc, t_wc = pose_arrays(frames.take(pa.array(rows_tr)))  # training poses only
    q_cw, t_cw = invert(q_wc, t_wc)
    pairs = train_pairs(q_wc, t_wc, train_pairs_per_image, max_axis_deg)
    _report(on_progress, f"matching {len(pairs)} training pairs and triangulating")
    tri, kp3d, verified = _triangulate(root, work / split_name, names[:n_tr], cams, cam_of[:n_tr], q_cw, t_cw,
                                       feats, pairs, seed)
    lap("triangulate")
    pids = np.array(sorted(tri.points3D.keys()), dtype=np.int64)
    xyz = np.array([tri.points3D[int(p)].xyz for p in pids], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([tri.points3D[int(p)].color for p in pids], dtype=np.uint8).reshape(-1, 3)
    slot = np.full(int(pids.max()) + 1 if len(pids) else 1, -1, dtype=np.int64)
    slot[pids] = np.arange(len(pids))
    if query_global is not None and train_global is not None:
        near = top_k(query_global, train_global, query_pairs)
    else:
        bow = bow_vectors(feats, np.arange(len(rows)), np.arange(n_tr), seed=seed)
        near = top_k(bow[n_tr:], bow[:n_tr], query_pairs)
    lap("retrieve")
    _report(on_progress, f"localising {len(rows_te)} test images")
    n_te = len(rows_te)
    q_out, t_out = np.full((n_te, 4), np.nan), np.full((n_te, 3), np.nan)
    ok = np.zeros(n_te, dtype=bool)
    n_inl, n_match = np.zeros(n_te, dtype=np.int64), np.zeros(n_te, dtype=np.int64)
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = float(max_error_px)
    est.ransac.random_seed = int(seed)
    est.ransac.max_num_trials = 2000  # an image with < ~15 % inliers is a failure either way
    refine = pycolmap.AbsolutePoseRefinementOptions()
    for k in range(n_te):
        qi = n_tr + k
        corr = []
        for j, m in zip(near[k], match_many(feats.unit_of(qi), [feats.unit_of(int(j)) for j in near[k]]),
                        strict=True):
            pid = kp3d[int(j)][m[:, 1]]
            corr.append(np.stack([m[:, 0], slot[np.maximum(pid, 0)]], axis=1)[pid >= 0])
        c = np.unique(np.concatenate(corr), axis=0) if corr else np.zeros((0, 2), dtype=np.int64)
        n_match[k] = len(c)
        if len(c) < max(min_inliers, 4):
            continue
        res = pycolmap.estimate_and_refine_absolute_pose(
            feats.xy_of(qi)[c[:, 0]].astype(np.float64), xyz[c[:, 1]], cams[cam_of[qi]], est, refine)
        if res is None or int(res["num_inliers"]) < min_inliers:
            continue
        cw = res["cam_from_world"]
        x, y, z, w = np.asarray(cw.rotation.quat, dtype=np.float64)
        qk, tk = invert(quat_canonical(np.array([[w, x, y, z]])), np.asarray(cw.translation)[None])
        q_out[k], t_out[k] = qk[0], tk[0]
        ok[k], n_inl[k] = True, int(res["num_inliers"])
    lap("localize")
    return {"rows_train": rows_tr, "rows_test": rows_te, "q": q_out, "t": t_out, "ok": ok, "n_inliers": n_inl,
            "n_matches": n_match, "points_xyz": xyz, "points_rgb": rgb,
            "counts": {"train_images": int(n_tr), "test_images": int(n_te), "cameras": len(cams),
                       "keypoints": int(len(feats.xy)), "extracted": int(fresh), "train_pairs": int(len(pairs)),
                       "verified_pairs": int(verified), "points": int(len(xyz)), "query_pairs": int(near.size),
                       "localised": int(ok.sum())},
            "extractor": extractor, "seconds": seconds, "cpu_seconds": cpu}
