#!/bin/bash
# Builds and runs every benchmark (bench/<name>.cpp -> target bench_<name>) in Release and prints
# each one's summary table (its output lines starting with '|'). Full logs: BUILD/bench/logs/.
#   bench/run.sh [--build DIR] [ARGS...]     ARGS go to every benchmark (e.g. --benchmark_min_time=1)
# Default build dir: build-bench in the source tree (configured with tests off). Timings are
# only meaningful on an otherwise idle machine; the benchmarks report wall and CPU rates.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
src=$(dirname "$here")
build=$src/build-bench
if [ "${1:-}" = "--build" ]; then build=$2; shift 2; fi
if [ -f "$build/CMakeCache.txt" ]; then
  cmake -S "$src" -B "$build" -DCVSID_BUILD_BENCH=ON -DCVSID_NATIVE=ON >/dev/null
else
  cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCVSID_BUILD_BENCH=ON -DCVSID_BUILD_TESTS=OFF -DCVSID_NATIVE=ON >/dev/null
fi
targets=""
for f in "$here"/*.cpp; do targets="$targets bench_$(basename "$f" .cpp)"; done
# shellcheck disable=SC2086  # one word per target
cmake --build "$build" --target $targets -j"$(nproc)"
mkdir -p "$build/bench/logs"
status=0
for t in $targets; do
  echo "== $t"
  "$build/bench/$t" "$@" 2>&1 | tee "$build/bench/logs/$t.txt" || status=1
done
echo
echo "== summary ($(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg))"
for t in $targets; do
  echo "$t:"
  grep '^|' "$build/bench/logs/$t.txt" || { echo "  (no table: see $build/bench/logs/$t.txt)"; status=1; }
done
exit $status
