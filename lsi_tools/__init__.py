"""lsi_tools: geo-referenced per-image pose datasets for visual localization.

The package is laid out as the pipeline: ``core`` (schema, io, geometry), the stages ``ingest`` (converters),
``split``, ``validate``, ``export``, ``synth`` and ``torch``, and ``cli`` on top (the only code that prints).
``lsi_tools.io``, ``lsi_tools.schema`` and ``lsi_tools.errors`` are the short public names of their ``core``
modules.
"""

from lsi_tools.core.errors import LsiError, SourceLayoutError, ValidationError
from lsi_tools.core.version import __version__

__all__ = ["LsiError", "SourceLayoutError", "ValidationError", "__version__"]
