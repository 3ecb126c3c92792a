"""Public short name of ``lsi_tools.core.errors``: the typed errors the library raises."""

from lsi_tools.core.errors import (
    LsiError,
    MissingExtraError,
    OutputExistsError,
    SourceLayoutError,
    UsageError,
    ValidationError,
)

__all__ = ["LsiError", "MissingExtraError", "OutputExistsError", "SourceLayoutError", "UsageError",
           "ValidationError"]
