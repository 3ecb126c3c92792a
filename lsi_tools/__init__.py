"""lsi_tools: geo-referenced per-image pose datasets for visual localization.

The library never prints; ``lsi_tools.cli`` owns the console and exit codes.
"""

from lsi_tools.errors import LsiError, SourceLayoutError, ValidationError

__version__ = "0.1.0"

__all__ = ["LsiError", "SourceLayoutError", "ValidationError", "__version__"]
