#!/usr/bin/env bash
# Stop what infra/start-local.sh started (by PID).
set -u
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
STATE="${STATE:-$ROOT/.servers}"
for name in worker prefect mlflow; do
  if [ -f "$STATE/$name.pid" ]; then
    pid=$(cat "$STATE/$name.pid")
    kill "$pid" 2>/dev/null && echo "stopped $name ($pid)"
    rm -f "$STATE/$name.pid"
  fi
done
