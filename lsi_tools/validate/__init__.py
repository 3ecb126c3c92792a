"""``lsi validate``: findings, camera and split checks, leakage, and the report (JSON and HTML).

``validate_dataset(root, split=None)`` returns a ``Report``; ``validate.report`` writes it.
"""

from lsi_tools.core.checks import Finding
from lsi_tools.validate.dataset import validate_dataset
from lsi_tools.validate.findings import Report

__all__ = ["Finding", "Report", "validate_dataset"]
