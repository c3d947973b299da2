"""Shared pytest configuration."""

from __future__ import annotations

import os

# Headless everywhere: highway-env / pygame must never open a window.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from real_servers import servers  # noqa: F401  (the session's mlflow + prefect servers)
