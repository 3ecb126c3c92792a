"""Source-format converters. The registry is an explicit dict: add a module, then a line here."""

from __future__ import annotations

from lsi_tools.ingest.base import Converter, FrameChunk, run_conversion
from lsi_tools.ingest.cambridge import Cambridge
from lsi_tools.ingest.fourseasons import FourSeasons
from lsi_tools.ingest.kapture import Kapture
from lsi_tools.ingest.navvis import NavvisIndoor
from lsi_tools.ingest.nvm import NvmModel
from lsi_tools.ingest.posecsv import PoseCsv
from lsi_tools.ingest.rig import RigCapture
from lsi_tools.ingest.sevenscenes import SevenScenes

REGISTRY: dict[str, type] = {
    "navvis-indoor": NavvisIndoor,
    "cambridge": Cambridge,
    "7scenes": SevenScenes,
    "rig": RigCapture,
    "csv": PoseCsv,
    "nvm": NvmModel,
    "kapture": Kapture,
    "4seasons": FourSeasons,
}

__all__ = ["REGISTRY", "Converter", "FrameChunk", "run_conversion"]
