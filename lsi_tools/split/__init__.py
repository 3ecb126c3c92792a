"""Split strategies (pure functions on the frame table) and the leakage measures of a split.

``official_split``, ``random_split`` and ``spatial_split`` return a ``SplitResult``; ``locations`` and
``nearest_same_floor`` are the location view they share with the validation report.
"""

from lsi_tools.split.locations import FLOOR_DZ, Locations, locations, nearest_same_floor
from lsi_tools.split.strategies import (
    FRACTION_TOL,
    SAME_PLACE,
    SplitResult,
    official_split,
    random_split,
    spatial_split,
)

__all__ = ["FLOOR_DZ", "FRACTION_TOL", "SAME_PLACE", "Locations", "SplitResult", "locations",
           "nearest_same_floor", "official_split", "random_split", "spatial_split"]
