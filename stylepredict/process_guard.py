"""Nothing the CLI starts outlives it; Prefect's own log lines go to a file, not the terminal.

A command that runs flows starts servers as child processes (Prefect's temporary API server,
a local Dask cluster, MLflow's ``git`` probe). :func:`guard` makes their end certain:

- ``SIGTERM`` becomes a ``KeyboardInterrupt`` in the main thread, so ``finally`` blocks and
  ``atexit`` hooks (where Prefect stops its server) run as on Ctrl-C;
- with ``stop_on_first_signal`` (``serve``) the first ``SIGINT``/``SIGTERM`` stops every
  descendant (``SIGTERM``, then ``SIGKILL`` after :data:`GRACE_S`) and exits with 130/143 at
  once, whatever the scheduler loop is doing;
- a watchdog process, started first, records the command's descendants twice a second and,
  when the command dies by any means (``kill -9`` included: its pipe closes), stops the ones
  still alive the same way. A descendant is recognised by pid *and* start time, so a reused
  pid is never signalled; one started after the last poll is found by the marker
  (:data:`GUARD_ENV`) it inherited in its environment.

:func:`route_prefect_logs` writes a Prefect logging configuration that sends Prefect's
console handler to ``<data_dir>/logs/prefect.log``; the command's own one-line error stays
on the terminal.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = [
    "GRACE_S",
    "PREFECT_LOG_NAME",
    "guard",
    "route_prefect_logs",
    "stop_processes",
]

#: Time a process gets between SIGTERM and SIGKILL [s] (Prefect's server stops in < 2 s).
GRACE_S = 5.0
#: Environment variable marking the processes a guarded command started (``pid:start time``).
GUARD_ENV = "STYLEPREDICT_GUARDED_BY"
#: How often the watchdog lists the command's descendants [s].
POLL_S = 0.5
PREFECT_LOG_NAME = "prefect.log"
_installed = False


def _identity(proc: Any) -> tuple[int, float]:
    return proc.pid, proc.create_time()


def stop_processes(procs: list[Any], grace_s: float = GRACE_S) -> list[int]:
    """SIGTERM each process, wait up to ``grace_s``, SIGKILL the survivors.

    Args:
        procs: ``psutil.Process`` objects.
        grace_s: seconds between SIGTERM and SIGKILL.

    Returns:
        The pids that had to be killed with SIGKILL.
    """
    import psutil

    alive = []
    for p in procs:
        with contextlib.suppress(psutil.Error):
            p.terminate()
            alive.append(p)
    _gone, still = psutil.wait_procs(alive, timeout=grace_s)
    killed = []
    for p in still:
        with contextlib.suppress(psutil.Error):
            p.kill()
            killed.append(p.pid)
    psutil.wait_procs(still, timeout=grace_s)
    return killed


def _descendants(exclude: set[int]) -> list[Any]:
    import psutil

    try:
        kids = psutil.Process().children(recursive=True)
    except psutil.Error:
        return []
    return [k for k in kids if k.pid not in exclude]


def _watch(parent_pid: int, grace_s: float) -> int:
    """The watchdog's loop (runs in its own process): see the module docstring."""
    import psutil

    me = os.getpid()
    try:
        parent = psutil.Process(parent_pid)
    except psutil.Error:
        return 0
    seen: dict[tuple[int, float], Any] = {}
    done = threading.Event()

    def wait_for_eof() -> None:
        with contextlib.suppress(OSError):
            while sys.stdin.buffer.read(1):
                pass
        done.set()

    threading.Thread(target=wait_for_eof, daemon=True).start()
    while not done.is_set():
        try:
            for child in parent.children(recursive=True):
                if child.pid != me:
                    with contextlib.suppress(psutil.Error):
                        seen.setdefault(_identity(child), child)
        except psutil.Error:
            break
        done.wait(POLL_S)
    left = []
    for (pid, started), proc in seen.items():
        with contextlib.suppress(psutil.Error):
            if proc.is_running() and proc.create_time() == started and pid != me:
                left.append(proc)
    # a descendant started since the last poll was never seen; it still carries the command's
    # marker in its environment (inherited from the command)
    token = f"{parent_pid}:{parent.create_time()}"
    known = {p.pid for p in left}
    for proc in psutil.process_iter():
        if proc.pid in known or proc.pid == me:
            continue
        with contextlib.suppress(psutil.Error):
            if proc.environ().get(GUARD_ENV) == token:
                left.append(proc)
    if left:
        stop_processes(left, grace_s)
    return len(left)


def _start_watchdog(grace_s: float) -> subprocess.Popen[bytes]:
    code = (
        "import sys; from stylepredict.process_guard import _watch; "
        f"sys.exit(0 if _watch({os.getpid()}, {grace_s!r}) >= 0 else 1)"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # Ctrl-C in the terminal must not reach it first
        close_fds=True,
    )


def guard(
    *,
    stop_on_first_signal: bool = False,
    grace_s: float = GRACE_S,
    message: Callable[[str], None] | None = None,
) -> None:
    """Install the signal handlers and the watchdog of the module docstring (once).

    Args:
        stop_on_first_signal: the first SIGINT/SIGTERM stops the descendants and exits now.
        grace_s: seconds between SIGTERM and SIGKILL.
        message: where to say "stopping" (default: stderr).
    """
    global _installed
    if _installed or threading.current_thread() is not threading.main_thread():
        return
    _installed = True
    import psutil

    # children inherit the marker: the watchdog finds the ones it had no time to see
    os.environ[GUARD_ENV] = f"{os.getpid()}:{psutil.Process().create_time()}"
    say = message or (lambda text: print(text, file=sys.stderr, flush=True))
    watchdog = _start_watchdog(grace_s)
    exclude = {watchdog.pid}

    def _stop_now(signum: int, _frame: FrameType | None) -> None:
        say(f"stopping on {signal.Signals(signum).name}: ending child processes")
        stop_processes(_descendants(exclude), grace_s)
        os._exit(128 + signum)

    def _interrupt(signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    if stop_on_first_signal:
        signal.signal(signal.SIGINT, _stop_now)
        signal.signal(signal.SIGTERM, _stop_now)
    else:
        signal.signal(signal.SIGTERM, _interrupt)


def route_prefect_logs(data_dir: str | Path) -> Path:
    """Send Prefect's console log handler to ``<data_dir>/logs/prefect.log``.

    Sets ``PREFECT_LOGGING_SETTINGS_PATH`` (unless the environment already names a file) to a
    copy of Prefect's own configuration whose ``console`` handler writes to that file. Call it
    before Prefect is imported.

    Returns:
        The log file.
    """
    import yaml

    root = Path(data_dir).resolve()
    log = root / "logs" / PREFECT_LOG_NAME
    if os.environ.get("PREFECT_LOGGING_SETTINGS_PATH"):
        return log
    import importlib.util

    spec = importlib.util.find_spec("prefect")
    if spec is None or spec.origin is None:
        return log
    default = Path(spec.origin).parent / "logging" / "logging.yml"
    config = yaml.safe_load(default.read_text())
    config.setdefault("handlers", {})["console"] = {
        "level": 0,
        "class": "logging.FileHandler",
        "formatter": "standard",
        "filename": str(log),
        "encoding": "utf-8",
    }
    log.parent.mkdir(parents=True, exist_ok=True)
    settings = root / "logs" / "prefect-logging.yml"
    settings.write_text(yaml.safe_dump(config, sort_keys=False))
    os.environ["PREFECT_LOGGING_SETTINGS_PATH"] = str(settings)
    return log
