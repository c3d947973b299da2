"""The Prefect server a scheduling command needs: set, reachable, and not the temporary one."""

from __future__ import annotations

NO_SCHEDULER = (
    "needs a Prefect server with a scheduler, and PREFECT_API_URL is not set (Prefect's "
    "temporary server cannot schedule): run infra/start-local.sh and export the "
    "PREFECT_API_URL it prints, or set PREFECT_API_URL to your server"
)


def require_server(command: str) -> str:
    """The Prefect API URL, checked reachable; refuses the temporary server.

    Raises:
        ConfigError: no PREFECT_API_URL, or the server does not answer.
    """
    from prefect.settings import get_current_settings

    from stylepredict.errors import ConfigError

    url = get_current_settings().api.url
    if not url:
        raise ConfigError(f"{command} {NO_SCHEDULER}")
    from prefect.client.orchestration import get_client

    with get_client(sync_client=True) as client:
        error = client.api_healthcheck()
    if error is not None:
        raise ConfigError(
            f"{command}: the Prefect server at {url} does not answer "
            f"({' '.join(str(error).split())[:200]}); start it (infra/start-local.sh)"
        )
    return str(url)
