#!/usr/bin/env bash
# Start a real MLflow tracking server, a Prefect server and a process worker on 127.0.0.1,
# for demos and manual tests. PIDs and logs go to $STATE (default ./.servers); stop with
# infra/stop-local.sh. Then: export the two URLs printed at the end.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${BIN:-$ROOT/.venv/bin}"
STATE="${STATE:-$ROOT/.servers}"
MLFLOW_PORT="${MLFLOW_PORT:-5000}"
PREFECT_PORT="${PREFECT_PORT:-4200}"
HOST=127.0.0.1
mkdir -p "$STATE"

"$BIN/mlflow" server --host "$HOST" --port "$MLFLOW_PORT" --workers 1 \
  --backend-store-uri "sqlite:///$STATE/mlflow.db" --artifacts-destination "$STATE/mlartifacts" \
  >"$STATE/mlflow.log" 2>&1 &
echo $! >"$STATE/mlflow.pid"

PREFECT_HOME="$STATE/prefect" PREFECT_SERVER_ANALYTICS_ENABLED=false \
  "$BIN/prefect" server start --host "$HOST" --port "$PREFECT_PORT" >"$STATE/prefect.log" 2>&1 &
echo $! >"$STATE/prefect.pid"

wait_for() {  # url, name
  for _ in $(seq 1 120); do
    if curl -fsS "$1" >/dev/null 2>&1; then echo "$2 is up: $1"; return 0; fi
    sleep 1
  done
  echo "$2 did not come up; see $STATE" >&2; return 1
}
wait_for "http://$HOST:$MLFLOW_PORT/health" mlflow
wait_for "http://$HOST:$PREFECT_PORT/api/health" prefect

if [ "${WITH_WORKER:-1}" = 1 ]; then
  PREFECT_API_URL="http://$HOST:$PREFECT_PORT/api" "$BIN/prefect" work-pool create stylepredict --type process >/dev/null 2>&1 || true
  PREFECT_API_URL="http://$HOST:$PREFECT_PORT/api" "$BIN/prefect" worker start --pool stylepredict \
    >"$STATE/worker.log" 2>&1 &
  echo $! >"$STATE/worker.pid"
fi
echo "export MLFLOW_TRACKING_URI=http://$HOST:$MLFLOW_PORT"
echo "export PREFECT_API_URL=http://$HOST:$PREFECT_PORT/api"
