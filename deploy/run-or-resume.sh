#!/usr/bin/env bash
# Start a swarm run, or resume it if an earlier attempt was cut short (reboot, OOM kill, crash).
#   deploy/run-or-resume.sh CONFIG.yaml RUN_DIR [extra `swarm run` flags]
# Exit codes: those of `swarm run` / `swarm resume` (0 done, 1 failed, 2 bad input, 130 interrupted).
set -euo pipefail
if [ $# -lt 2 ]; then
    echo "usage: $0 CONFIG.yaml RUN_DIR [swarm run flags...]" >&2
    exit 2
fi
config=$1 run_dir=$2
shift 2
swarm=${SWARM:-swarm}
if [ -f "$run_dir/summary.json" ] && [ ! -d "$run_dir/checkpoints/coordinator" ]; then
    echo "$run_dir: finished inproc run; nothing to do" >&2
    exit 0
fi
if [ -d "$run_dir/checkpoints/coordinator" ]; then
    # A run that finished says so (exit 2 with "nothing to resume"); treat that as done.
    out=$("$swarm" resume "$run_dir" --no-progress 2>&1) && { echo "$out"; exit 0; }
    code=$?
    case "$out" in
        *"nothing to resume"*) echo "$run_dir: already complete"; exit 0 ;;
        *) echo "$out" >&2; exit "$code" ;;
    esac
fi
exec "$swarm" run --config "$config" --out "$run_dir" --no-progress "$@"
