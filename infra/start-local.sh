#!/usr/bin/env bash
# Start a real MLflow tracking server, a Prefect server and a process worker (pool
# "stylepredict") on 127.0.0.1, for demos, manual tests and the nightly deployment.
# Each runs in its own process group; PIDs and logs go to $STATE (default ./.servers).
# Stop everything with infra/stop-local.sh. Then export the two URLs printed at the end.
#
# Settings (environment): BIN (the venv's bin, default ./.venv/bin), STATE, MLFLOW_PORT (5000),
# PREFECT_PORT (4200), WITH_WORKER (1), POOL (stylepredict), MLFLOW_SERVER_ENABLE_JOB_EXECUTION
# (false). The worker runs flow runs with MLFLOW_TRACKING_URI pointing at this MLflow server.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${BIN:-$ROOT/.venv/bin}"
STATE="${STATE:-$ROOT/.servers}"
MLFLOW_PORT="${MLFLOW_PORT:-5000}"
PREFECT_PORT="${PREFECT_PORT:-4200}"
POOL="${POOL:-stylepredict}"
HOST=127.0.0.1
MLFLOW_URL="http://$HOST:$MLFLOW_PORT"
PREFECT_URL="http://$HOST:$PREFECT_PORT/api"
mkdir -p "$STATE"

start() {  # name, command…: run in a new session (its own process group), record the PID
  local name=$1; shift
  if [ -f "$STATE/$name.pid" ] && kill -0 "$(cat "$STATE/$name.pid")" 2>/dev/null; then
    echo "$name already running ($(cat "$STATE/$name.pid")); infra/stop-local.sh stops it" >&2
    exit 1
  fi
  setsid "$@" >"$STATE/$name.log" 2>&1 < /dev/null &
  echo $! >"$STATE/$name.pid"
}

wait_for() {  # url, name
  for _ in $(seq 1 180); do
    if curl -fsS "$1" >/dev/null 2>&1; then echo "$2 is up: $1"; return 0; fi
    sleep 1
  done
  echo "$2 did not come up in 180 s; see $STATE/$2.log" >&2; return 1
}

# MLflow's job runner (eight huey consumers for its GenAI jobs, which StylePredict never submits)
# is off unless asked for: about 65 CPU-s saved per start on a 2-core machine (docs/RELIABILITY.md)
start mlflow env MLFLOW_SERVER_ENABLE_JOB_EXECUTION="${MLFLOW_SERVER_ENABLE_JOB_EXECUTION:-false}" \
  "$BIN/mlflow" server --host "$HOST" --port "$MLFLOW_PORT" --workers 1 \
  --backend-store-uri "sqlite:///$STATE/mlflow.db" --artifacts-destination "$STATE/mlartifacts"
start prefect env PREFECT_HOME="$STATE/prefect" PREFECT_SERVER_ANALYTICS_ENABLED=false \
  "$BIN/prefect" server start --host "$HOST" --port "$PREFECT_PORT"
wait_for "$MLFLOW_URL/health" mlflow
wait_for "$PREFECT_URL/health" prefect

if [ "${WITH_WORKER:-1}" = 1 ]; then
  PREFECT_API_URL="$PREFECT_URL" PREFECT_HOME="$STATE/prefect" \
    "$BIN/prefect" work-pool create "$POOL" --type process >/dev/null 2>&1 || true
  start worker env PREFECT_API_URL="$PREFECT_URL" PREFECT_HOME="$STATE/prefect" \
    MLFLOW_TRACKING_URI="$MLFLOW_URL" PATH="$BIN:$PATH" \
    "$BIN/prefect" worker start --pool "$POOL" --type process
  echo "worker started on pool $POOL (log: $STATE/worker.log)"
fi
echo "export MLFLOW_TRACKING_URI=$MLFLOW_URL"
echo "export PREFECT_API_URL=$PREFECT_URL"
