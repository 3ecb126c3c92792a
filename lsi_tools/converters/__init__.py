"""Source-format converters. The registry is an explicit dict: add a module, then a line here."""

from __future__ import annotations

from lsi_tools.converters.base import Converter, FrameChunk, run_conversion
from lsi_tools.converters.navvis import NavvisIndoor

REGISTRY: dict[str, type] = {
    "navvis-indoor": NavvisIndoor,
}

__all__ = ["REGISTRY", "Converter", "FrameChunk", "run_conversion"]
