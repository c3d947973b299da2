"""Headless Chromium for the page test: installed by scripts/ensure-chromium.sh when missing."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def ensure_chromium() -> Path:
    """Install Chromium if needed; fail the test (never skip) when it cannot be had."""
    proc = subprocess.run(
        ["sh", str(ROOT / "scripts" / "ensure-chromium.sh")],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    if proc.returncode != 0 or not CHROMIUM.is_file():
        pytest.fail(
            "headless Chromium is required for the report page test and could not be installed: "
            + (proc.stderr.strip() or proc.stdout.strip() or "unknown reason"),
            pytrace=False,
        )
    return CHROMIUM


def screenshot(page: Path, out: Path, profile: Path, size: str = "1280,2000") -> Path:
    """Render ``page`` (file://) to ``out`` (PNG)."""
    chromium = ensure_chromium()
    cmd = [
        str(chromium),
        *FLAGS,
        f"--user-data-dir={profile}",
        f"--screenshot={out}",
        f"--window-size={size}",
        page.resolve().as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if proc.returncode != 0 or not out.is_file():
        pytest.fail(
            f"chromium screenshot failed ({proc.returncode}): {proc.stderr[-500:]}", pytrace=False
        )
    return out
