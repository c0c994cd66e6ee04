#!/usr/bin/env bash
# Runs per second of `cosim sweep` through a Dask scheduler started apart (as on a
# cluster), with 1, 2 and 4 worker processes of one thread each, for the two pythonfmu
# FMUs, the native plant with the Python controller, and the two native FMUs. Everything
# on 127.0.0.1.
# Usage, from the project folder with the project installed:
#   bash docs/sweep_throughput.sh [RUNS (default 128)] [BUILD_DIR (default build)] [ROUNDS (default 1)]
# Each round sweeps every pair in turn, so that a change of the machine's speed falls on all.
set -euo pipefail
runs=${1:-128}
build=$(realpath -m "${2:-build}")
rounds=${3:-1}
python build_fmu.py --out "$build" >/dev/null
work=$(mktemp -d)
port=$(python -c "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
addr=tcp://127.0.0.1:$port
cleanup() { kill $(jobs -p) 2>/dev/null || true; wait || true; rm -rf "$work"; }
trap cleanup EXIT
(cd "$work" && exec dask scheduler --host 127.0.0.1 --port "$port" --no-dashboard \
    >scheduler.log 2>&1) &
workers() {  # wait until the scheduler has exactly $1 workers
    python -c "
from distributed import Client
with Client('$addr', timeout=60) as c:
    while len(c.nthreads()) != $1:
        import time; time.sleep(0.2)"
}
cpu() {  # CPU seconds the workers have used so far (they are idle between sweeps)
    python -c "
import time
from distributed import Client
with Client('$addr', timeout=60) as c:
    print(sum(c.run(time.process_time).values()))"
}
echo "runs  workers  plant + controller                             runs/s  worker CPU ms/run"
for n in 1 2 4; do
    (cd "$work" && exec dask worker "$addr" --nworkers "$n" --nthreads 1 --no-dashboard \
        >"workers$n.log" 2>&1) &
    wpid=$!
    workers "$n"
    for round in $(seq "$rounds"); do
    for pair in FingerPlant+BacksteppingController FingerPlantNative+BacksteppingController \
                FingerPlantNative+BacksteppingControllerNative; do
        before=$(cpu)
        line=$(cd "$work" && cosim sweep --scheduler "$addr" --runs "$runs" --stop-time 10 \
            --plant "$build/${pair%+*}.fmu" --controller "$build/${pair#*+}.fmu" \
            --out "$work/out" 2>>"$work/sweep.log" | tail -1) || true  # exit 1: some runs failed
        ms=$(python -c "print(f'{($(cpu) - $before) / $runs * 1000:.0f}')")
        rate=$(sed -n 's/.*: \([0-9.]*\) runs\/s.*/\1/p' <<<"$line")
        printf "%-5s %-8s %-46s %-7s %-6s (%s)\n" "$runs" "$n" "$pair" "$rate" "$ms" "${line%%;*}"
    done
    done
    kill "$wpid"
    wait "$wpid" || true
    workers 0
done
