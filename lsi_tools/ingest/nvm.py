"""A VisualSfM NVM_V3 model (e.g. Aachen Day-Night's) -> lsi_tools frames (``lsi convert nvm``).

Source: one ``MODEL.nvm`` (layout in ``readers/nvm.py``) and the folder its image names are relative to
(``--images``, default the model's folder). Each camera line gives a pose and its own intrinsics; each image
is its own capture location (a single-camera format), and nothing is geo-referenced.

Pose chain: the NVM stores ``q_cam_from_world`` (w first) and the camera CENTRE ``C``, so
``world_from_cam_q = conj(q_cam_from_world)`` and ``world_from_cam_t = C`` (no translation to invert).

Intrinsics: COLMAP ``SIMPLE_RADIAL f cx cy k`` with f the camera's focal, the principal point at the image
centre (``cx = w / 2, cy = h / 2``, VisualSfM's assumption) and ``k = -radial`` (VisualSfM's coefficient
undistorts measured points, COLMAP's distorts ideal ones; the first-order inverse, as COLMAP's ExportNVM and
kapture's importer write it). Width and height come from the image headers, so an image that is absent
keeps its pose but gets no intrinsics (counted in the notes). Only the first model is read; further models
(each in its own frame) are counted in the notes.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import quat_canonical, quat_conjugate
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, base_manifest, image_sizes, sha256_file, unit_quaternions
from lsi_tools.ingest.readers.nvm import read_nvm


@dataclass(frozen=True)
class NvmModel:
    """Converter of the first model of an NVM_V3 file, with per-image SIMPLE_RADIAL intrinsics."""

    IMAGE_TRANSFER_FLAG = "--image-mode"  # --images is the image folder here

    src: Path = option("the NVM_V3 model file", positional=True)
    images: Path | None = option("folder the NVM's image names are relative to (default: the model's folder)",
                                 default=None, type=Path)
    scene: str = option("scene name written to every frame", default="nvm")
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def _image_root(self) -> Path:
        return Path(self.images) if self.images is not None else Path(self.src).parent

    def frames(self) -> Iterator[FrameChunk]:
        path = Path(self.src)
        cams = read_nvm(path)

        def locate(i: int) -> tuple[Path, int]:
            return path, int(cams.lines[i])

        q = quat_canonical(quat_conjugate(unit_quaternions(cams.q_cam_from_world, locate,
                                                           what="quaternion qw qx qy qz").q))
        if self.images is not None and not Path(self.images).is_dir():  # given by hand: a typo, not "no images"
            raise SourceLayoutError(self.images, None, "the --images folder the NVM's image names are relative to",
                                    "a file" if Path(self.images).exists() else "no such folder")
        root = SourceRoot(self._image_root())
        rel = root.clean(cams.names, locate)
        root.refuse_duplicates(rel, locate)
        exists = root.find(rel, locate)
        sources = root.sources(rel, exists)
        widths, heights = image_sizes(sources)
        n = len(rel)
        sized = [w is not None and h is not None for w, h in zip(widths, heights, strict=True)]
        params = [[f, w / 2, h / 2, -r] if w is not None and h is not None else None
                  for f, r, w, h in zip(cams.focal.tolist(), cams.radial.tolist(), widths, heights, strict=True)]
        ids = [f"{self.scene}/{r.rsplit('.', 1)[0]}" for r in rel.tolist()]
        self._state.update(files={path.name: sha256_file(path)}, n=n, missing=n - int(exists.sum()),
                           sized=sum(sized), further=cams.further_models)
        yield FrameChunk({
            "image_id": ids, "dataset": ["nvm"] * n, "scene": [self.scene] * n, "location_id": ids,
            "sequence": [r.rpartition("/")[0] for r in rel.tolist()], "camera_id": ["cam0"] * n,
            "world_from_cam_q": q, "world_from_cam_t": cams.centre, "is_ceiling": np.zeros(n, bool),
            "camera_model": ["SIMPLE_RADIAL" if s else None for s in sized], "params": params,
            "width": widths, "height": heights,
            "image_path": [f"images/{r}" if e else None for r, e in zip(rel.tolist(), exists, strict=True)],
        }, sources, headers_read=True)

    def manifest(self) -> dict[str, Any]:
        s = self._state
        notes = []
        if s["missing"]:  # an image that exists has a readable header (image_sizes refuses the others)
            notes.append(f"warning: {s['missing']} of {s['n']} images missing (poses kept; no size, so their "
                         "intrinsics are left null)")
        if s["further"]:
            notes.append(f"warning: {s['further']} further model(s) in {Path(self.src).name} not read "
                         "(each has its own frame)")
        return base_manifest(
            f"nvm/{self.scene}", "nvm", "NVM_V3 (VisualSfM)", self._image_root(), s["files"],
            licence="as provided by the model's owner (not stated in the NVM file)",
            world_frame=("nvm-world", f"the frame of the first model of {Path(self.src).name} (VisualSfM's "
                                      "arbitrary SfM frame and scale unless the model was aligned)"),
            notes=notes,
            intrinsics={"source": Path(self.src).name, "model": "SIMPLE_RADIAL f cx cy k (k = -NVM radial, "
                        "principal point at the image centre)", "per_image": True,
                        "frames": s["sized"]})
