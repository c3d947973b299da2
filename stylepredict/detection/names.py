"""The detectors' names, apart from their code: the command line checks a ``--detector``
choice (``models.choices.check_detector``) without loading numba or scipy."""

from __future__ import annotations

KINEMATIC = "kinematic"
PAPER = "paper"
LEARNED = "learned"
LANES = "lanes"
#: The selectable detectors.
DETECTORS: tuple[str, ...] = (KINEMATIC, PAPER, LEARNED, LANES)
DEFAULT_DETECTOR = LANES  # the rule of docs/DETECTION.md ("Choosing the default")
