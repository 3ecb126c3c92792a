"""Image transforms on (C, H, W) tensors, and the PoseNet/PoseLSTM protocol built from them.

The protocol (Kendall et al. 2015, kept by PoseLSTM): scale the shorter side to 256, then a random 224x224
crop for training and the centre crop for testing, with the training split's mean image subtracted. The
ImageNet backbone of the reference regressor wants ImageNet normalisation instead of the mean image, so
both are offered. Transforms are plain callables (picklable, so DataLoader workers can use them);
randomness comes from torch's generator, which DataLoader seeds differently in every worker.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F

from lsi_tools.torch.decode import resized_shape

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Compose:
    def __init__(self, steps: Sequence[Callable[[torch.Tensor], torch.Tensor]]) -> None:
        self.steps = list(steps)

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        for step in self.steps:
            img = step(img)
        return img

    def __repr__(self) -> str:
        return f"Compose({self.steps!r})"


class Resize:
    """Scale so the shorter side is ``short_side`` (bilinear with antialiasing, so shrinking averages)."""

    def __init__(self, short_side: int) -> None:
        self.short_side = int(short_side)

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        h, w = img.shape[-2:]
        size = resized_shape(h, w, self.short_side)
        if size == (h, w):
            return img
        out = F.interpolate(img[None], size=size, mode="bilinear", antialias=True, align_corners=False)
        return out[0]

    def __repr__(self) -> str:
        return f"Resize({self.short_side})"


class ToFloat:
    """uint8 [0, 255] -> float32 [0, 1]."""

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        return img.to(torch.float32).div_(255.0) if img.dtype == torch.uint8 else img.to(torch.float32)


def _check_crop(img: torch.Tensor, size: int) -> tuple[int, int]:
    h, w = img.shape[-2:]
    if h < size or w < size:
        raise ValueError(f"image {h}x{w} is smaller than the {size}x{size} crop (resize first)")
    return h, w


class CenterCrop:
    """The ``size`` x ``size`` window in the middle (offsets rounded down, as (H - size) // 2)."""

    def __init__(self, size: int) -> None:
        self.size = int(size)

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        h, w = _check_crop(img, self.size)
        top, left = (h - self.size) // 2, (w - self.size) // 2
        return img[..., top:top + self.size, left:left + self.size]

    def __repr__(self) -> str:
        return f"CenterCrop({self.size})"


class RandomCrop:
    """A ``size`` x ``size`` window at a uniformly random offset (every valid offset equally likely)."""

    def __init__(self, size: int, generator: torch.Generator | None = None) -> None:
        self.size = int(size)
        self.generator = generator

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        h, w = _check_crop(img, self.size)
        top = int(torch.randint(0, h - self.size + 1, (1,), generator=self.generator))
        left = int(torch.randint(0, w - self.size + 1, (1,), generator=self.generator))
        return img[..., top:top + self.size, left:left + self.size]

    def __repr__(self) -> str:
        return f"RandomCrop({self.size})"


class Normalize:
    """Per-channel (x - mean) / std on a float image."""

    def __init__(self, mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD) -> None:
        self.mean = torch.tensor(mean, dtype=torch.float32).view(-1, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(-1, 1, 1)

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        return (img - self.mean) / self.std


class SubtractMean:
    """Subtract a (C, H, W) mean image (PoseNet's); the image must have been resized to the mean's shape."""

    def __init__(self, mean_image: torch.Tensor) -> None:
        self.mean_image = mean_image.to(torch.float32)

    def __call__(self, img: torch.Tensor) -> torch.Tensor:
        if img.shape != self.mean_image.shape:
            raise ValueError(f"image shape {tuple(img.shape)} differs from the mean image's "
                             f"{tuple(self.mean_image.shape)}")
        return img - self.mean_image


def _protocol(crop_step: Callable[[torch.Tensor], torch.Tensor], size: int,
              mean_image: torch.Tensor | None) -> Compose:
    if mean_image is None:
        return Compose([Resize(size), ToFloat(), crop_step, Normalize()])
    return Compose([Resize(size), ToFloat(), SubtractMean(mean_image), crop_step])


def posenet_train(size: int = 256, crop: int = 224, mean_image: torch.Tensor | None = None) -> Compose:
    """Training protocol: shorter side to ``size``, random ``crop`` window; the mean image subtracted
    before cropping when given (PoseNet), else ImageNet normalisation (for ImageNet backbones)."""
    return _protocol(RandomCrop(crop), size, mean_image)


def posenet_test(size: int = 256, crop: int = 224, mean_image: torch.Tensor | None = None) -> Compose:
    """Test protocol: as :func:`posenet_train` with the centre crop."""
    return _protocol(CenterCrop(crop), size, mean_image)
