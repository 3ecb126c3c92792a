"""The Report that ``lsi validate`` builds: findings, report sections and the inputs of their figures."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lsi_tools.core.checks import Finding

REPORT_VERSION = 1


@dataclass
class Report:
    """Findings plus report sections (format: lsi_tools.validate.report) and the inputs of their figures.

    ``plots`` holds arrays (positions, distances) that only the figures need; they stay out of the JSON.
    """

    root: str
    findings: list[Finding] = field(default_factory=list)
    sections: list[dict[str, Any]] = field(default_factory=list)
    plots: list[dict[str, Any]] = field(default_factory=list)
    split: str | None = None
    verdict: dict[str, Any] | None = None

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.level == "error"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_json(self) -> dict[str, Any]:
        levels = [f.level for f in self.findings]
        return {"lsi_report": REPORT_VERSION, "root": self.root, "split": self.split, "ok": self.ok,
                "counts": {k: levels.count(k) for k in ("error", "warning", "info")},
                "verdict": self.verdict, "findings": [f.to_json() for f in self.findings],
                "sections": self.sections}
