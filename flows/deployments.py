"""Deployments of the nightly flow, one name per route so no route overwrites another.

- ``stylepredict serve FOLDER``: ``nightly/nightly-serve``, run by this process
  (``flow.serve``); it needs a Prefect server with a scheduler (not the temporary one);
- ``stylepredict deploy FOLDER``: ``nightly/nightly-pool``, bound to the process work pool
  ``stylepredict`` with the repository root as its working directory (a worker runs it:
  ``infra/start-local.sh`` starts one);
- ``prefect deploy --all`` (``prefect.yaml``): ``nightly/nightly-yaml``.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from prefect.schedules import Cron

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .nightly import nightly_flow

NIGHTLY_CRON = "0 2 * * *"  # every night at 02:00
SERVE_NAME = "nightly-serve"
POOL_NAME = "nightly-pool"
WORK_POOL = "stylepredict"
REPO_ROOT = Path(__file__).resolve().parents[1]
ENTRYPOINT = "flows/nightly.py:nightly_flow"  # relative to REPO_ROOT, the working directory
DESCRIPTION = "Score new logs (each file once, by content hash) with the registered model."
TAGS = ["stylepredict", "nightly"]


def _parameters(folder: str, root: str, model: str | None) -> dict[str, Any]:
    params: dict[str, Any] = {"folder": folder, "root": root}
    if model:
        params["model"] = model
    return params


def serve_deployment(
    folder: str, root: str, cron: str = NIGHTLY_CRON, model: str | None = None
) -> Any:
    """The served deployment (a ``RunnerDeployment``) of the nightly flow over ``folder``.

    Its entrypoint is the absolute path of ``flows/nightly.py``, whatever the working folder.
    """
    deployment: Any = nightly_flow.to_deployment(
        name=SERVE_NAME,
        schedules=[Cron(cron, timezone="UTC")],
        parameters=_parameters(folder, root, model),
        description=DESCRIPTION,
        tags=TAGS,
    )
    deployment.entrypoint = f"{REPO_ROOT / ENTRYPOINT}"
    return deployment


def register(
    folder: str,
    root: str,
    cron: str = NIGHTLY_CRON,
    model: str | None = None,
    work_pool: str = WORK_POOL,
) -> Any:
    """Register ``nightly/nightly-pool`` on ``work_pool`` (created as a process pool if missing).

    Returns:
        The deployment id.
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import WorkPoolCreate
    from prefect.exceptions import ObjectAlreadyExists

    # an existing pool is kept as it is
    with get_client(sync_client=True) as client, contextlib.suppress(ObjectAlreadyExists):
        client.create_work_pool(WorkPoolCreate(name=work_pool, type="process"))
    sourced: Any = nightly_flow.from_source(source=str(REPO_ROOT), entrypoint=ENTRYPOINT)
    # ``to_deployment`` + ``apply`` is what ``flow.deploy(build=False, push=False)`` does for
    # one deployment, less its console output: a "deploying to a process work pool" notice,
    # "Successfully created/updated all deployments!" and a table, printed on stdout by a
    # rich Console of its own (no log level or flag turns the last two off); the command
    # prints one line of its own.
    deployment: Any = sourced.to_deployment(
        name=POOL_NAME,
        schedules=[Cron(cron, timezone="UTC")],
        parameters=_parameters(folder, root, model),
        description=DESCRIPTION,
        tags=TAGS,
    )
    return deployment.apply(work_pool_name=work_pool)


def serve(folder: str, root: str, cron: str = NIGHTLY_CRON, model: str | None = None) -> None:
    """Run the nightly schedule in this process until interrupted (``flow.serve``)."""
    from prefect import serve as prefect_serve

    prefect_serve(serve_deployment(folder, root, cron, model))
