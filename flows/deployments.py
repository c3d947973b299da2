"""Deployments with cron schedules: served by ``stylepredict serve`` (``flow.serve``, no work
pool needed) or registered for a work pool (``prefect.yaml`` at the repository root, or
``register``), e.g. nightly: ingest every new log in a folder, then features and scoring.
"""

from __future__ import annotations

from typing import Any

from prefect.schedules import Cron

from flows.nightly import nightly_flow

NIGHTLY_CRON = "0 2 * * *"  # every night at 02:00
NIGHTLY_NAME = "nightly-logs"


def nightly_deployment(
    folder: str, root: str, cron: str = NIGHTLY_CRON, timezone: str = "UTC"
) -> Any:
    """The nightly deployment of ``nightly_flow`` over ``folder`` (a ``RunnerDeployment``)."""
    return nightly_flow.to_deployment(
        name=NIGHTLY_NAME,
        schedules=[Cron(cron, timezone=timezone)],
        parameters={"folder": folder, "root": root},
        description="Ingest new logs (manifest: each file once), compute features, score styles.",
        tags=["stylepredict", "nightly"],
    )


def register(folder: str, root: str, cron: str = NIGHTLY_CRON) -> Any:
    """Register the nightly deployment (and its schedule) with the Prefect API; returns its id."""
    return nightly_deployment(folder, root, cron).apply()


def serve(folder: str, root: str, cron: str = NIGHTLY_CRON) -> None:
    """Run the nightly schedule in this process until interrupted (``flow.serve``)."""
    from prefect import serve as prefect_serve

    prefect_serve(nightly_deployment(folder, root, cron))
