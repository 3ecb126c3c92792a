"""The demo's report pages in a real browser (Debian's headless Chromium): no console errors, and the 3-D view
draws its cameras inside the canvas. Skipped, with the reason, where Chromium is not installed."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from lsi_tools.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (scripts/dev.sh installs "
                                "Debian's chromium package when run as root)")
pytest.importorskip("open3d")
pytest.importorskip("matplotlib")


def render(page, profile) -> tuple[str, str]:
    """(DOM after the page's scripts ran, browser log) of a page opened offline in headless Chromium."""
    r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
                        "--virtual-time-budget=5000", "--dump-dom", page.as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout, r.stderr


def test_demo_reports_render_without_errors_and_draw_the_3d_view(tmp_path):
    d = tmp_path / "demo"
    assert main(["demo", str(d), "--locations", "8", "--image-size", "32x24", "--no-train", "-q"]) == 0
    for name in ("official", "spatial-2m"):
        dom, log = render(d / f"report-{name}.html", tmp_path / f"profile-{name}")
        console = [ln for ln in log.splitlines() if "CONSOLE" in ln]
        assert console == [], console                       # no errors, no warnings, nothing logged
        drawn = [int(n) for n in re.findall(r'data-drawn="(\d+)"', dom)]
        assert drawn and drawn[0] >= 8 * 6 * 0.9, drawn     # (nearly) every camera inside the canvas
        assert len(re.findall(r"<img ", dom)) >= 12
