"""The paper's tables and figures, the report page, and behaviour-annotated MCAP.

- ``stylepredict.report.tables``: one run of Tables I–V (``paper_tables``), built from
  ``paper`` (the paper's numbers), ``presets`` (run sizes), the simulated study
  (``stylepredict.pipeline.sim_study``), ``builders`` (pure table builders) and ``render``
  (Markdown, CSV, MLflow).
- ``stylepredict.report.figures``: Figs. 3, 4 and 5 as PNG (matplotlib, Agg backend).
- ``stylepredict.report.page``: one static HTML page gathering a run's tables and figures.
- ``stylepredict.report.annotate``: a log plus behaviour topics for Foxglove Studio.

Heavy libraries (matplotlib, torch, highway-env) are imported inside the functions that need
them.
"""

from __future__ import annotations

from stylepredict.errors import StylePredictError


class ReportError(StylePredictError):
    """A table, figure, page or annotated log cannot be produced from the given inputs."""


__all__ = ["ReportError"]
