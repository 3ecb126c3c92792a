"""PyTorch side of lsi_tools: the pose Dataset, image caching and the reference regressor.

Importing this package needs the ``[torch]`` extra; without it a MissingExtraError names the extra.
Only this package (and, lazily, the ``prepare``/``train`` CLI commands) imports torch.

- :class:`PoseDataset` (``dataset``): images and world_from_cam poses of one split, torchvision style.
- ``transforms``: the PoseNet/PoseLSTM protocol (resize, random or centre 224 crop, mean image) on tensors.
- ``decode``: OpenCV reduced-size JPEG decoding and the upright rotation.
- ``prepare``: a resumable cache of upright, downscaled images (``lsi prepare``).
- ``features``, ``model``, ``train``, ``evaluate``: the frozen EfficientNet-Lite0 backbone with cached
  features, the PoseLSTM-style and PoseNet-style heads, training with validation on the train split and
  evaluation beside the retrieval, oracle and mean-pose baselines (``lsi train`` / ``lsi evaluate``).
"""

from __future__ import annotations

from lsi_tools.core.errors import MissingExtraError

try:
    import cv2  # noqa: F401
    import torch  # noqa: F401
except ImportError as _e:  # pragma: no cover - exercised only without the extra
    raise MissingExtraError(_e.name or "torch", "torch") from None

from lsi_tools.torch.dataset import PoseDataset, mean_image, pose_stats  # noqa: E402
from lsi_tools.torch.transforms import posenet_test, posenet_train  # noqa: E402

__all__ = ["PoseDataset", "mean_image", "pose_stats", "posenet_test", "posenet_train"]
