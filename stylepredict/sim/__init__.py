"""Simulation with highway-env: the paper's driver classes, episode recorder, ground truth.

Modules: ``drivers`` (driver classes, traffic env), ``recorder`` (episode → tracks, labels,
maneuvers, MCAP), ``maneuvers`` (ground-truth intervals), ``batch`` (many episodes, both cores),
``calibration`` (the paper's §VI-A loop). Importing a submodule sets ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
