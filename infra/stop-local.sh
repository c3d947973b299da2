#!/usr/bin/env bash
# Stop what infra/start-local.sh started: each process group gets SIGINT, then up to
# $GRACE seconds (default 15) to exit, then SIGKILL; says what it stopped and how.
set -u
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
STATE="${STATE:-$ROOT/.servers}"
GRACE="${GRACE:-15}"
status=0
KILL_WAIT=10  # [s] for the kernel to remove SIGKILLed processes
# a group is alive while it has a process that is not a zombie (exited, not yet reaped)
alive() { ps -eo pgid=,stat= | awk -v g="$1" '$1 == g && $2 !~ /^Z/ {found = 1} END {exit !found}'; }
for name in worker prefect mlflow; do
  file="$STATE/$name.pid"
  [ -f "$file" ] || continue
  pid=$(cat "$file")
  if ! alive "$pid"; then
    echo "$name ($pid) was not running"
    rm -f "$file"
    continue
  fi
  kill -INT -- "-$pid" 2>/dev/null
  for _ in $(seq 1 $((GRACE * 10))); do
    alive "$pid" || break
    sleep 0.1
  done
  if alive "$pid"; then
    kill -KILL -- "-$pid" 2>/dev/null
    for _ in $(seq 1 $((KILL_WAIT * 10))); do
      alive "$pid" || break
      sleep 0.1
    done
    if alive "$pid"; then
      echo "$name ($pid) still running after SIGKILL" >&2
      status=1
      continue
    fi
    echo "stopped $name ($pid, process group): SIGKILL after ${GRACE} s"
  else
    echo "stopped $name ($pid, process group): SIGINT"
  fi
  rm -f "$file"
done
exit $status
