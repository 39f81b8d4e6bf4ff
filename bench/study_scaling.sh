#!/bin/bash
# Study throughput of `cvsid study` (samples per second) for model D on a 5-minute protocol, with
# 1 and 2 OpenMP threads and 2 MPI ranks (1 thread each), and the scaling efficiency
# rate(2) / (2 rate(1)). An LHS design over K1, T1, K2, T2; the protocol is the Bruce test cut to
# 5 min (1 min rest, four 45 s stages, 1 min recovery); outputs: peak SBP, DBP at every stage end,
# the Emax range. Every run computes all samples in one batch (--batch N), so each thread's lanes
# are refilled until the study runs dry, as in a large study.
#   bench/study_scaling.sh [--build DIR] [N]     N samples (default 160; the issue's 10^4 takes
#                                                hours on 2 cores: the rate does not depend on N
#                                                once N >> lanes x threads)
# Timings are wall-clock of the whole command (start-up, HDF5 writes and the MPI merge included)
# and only meaningful on an otherwise idle machine: the load average is printed with them.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
src=$(dirname "$here")
build=$src/build-bench
if [ "${1:-}" = "--build" ]; then build=$2; shift 2; fi
N=${1:-160}
cvsid=$build/cli/cvsid
if [ ! -x "$cvsid" ]; then
  cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCVSID_BUILD_TESTS=OFF -DCVSID_WITH_MPI=ON -DCVSID_NATIVE=ON >/dev/null
  cmake --build "$build" --target cvsid -j"$(nproc)"
fi
work=$build/bench/study_scaling
mkdir -p "$work"
cat >"$work/study.toml" <<EOF
model = "closed-loop"
seed = 1
[protocol]
builtin = "bruce"
rest_s = 60
stage_s = 45
recovery_s = 60
[parameters]
K1 = [1.5, 2.5]
T1 = { dist = "log-uniform", min = 2, max = 8 }
K2 = [0.36, 0.60]
T2 = { dist = "log-uniform", min = 5, max = 20 }
[design]
type = "lhs"
N = $N
[[outputs]]
kind = "peak_sbp"
window = "exercise"
[[outputs]]
kind = "dbp"
at = "stage_ends"
[[outputs]]
kind = "range"
observable = "emax"
EOF
mpi=(mpirun -np 2 --oversubscribe)
[ "$(id -u)" = 0 ] && mpi=(mpirun --allow-run-as-root -np 2 --oversubscribe)

run() {  # label, then the command; prints "label seconds rate"
  local label=$1; shift
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >/dev/null 2>"$work/$label.log"
  t1=$(date +%s.%N)
  awk -v l="$label" -v a="$t0" -v b="$t1" -v n="$N" 'BEGIN { printf "%s %.2f %.4f\n", l, b - a, n / (b - a) }'
}
{
  run threads1 "$cvsid" --threads 1 study --config "$work/study.toml" --out "$work/t1.h5" --batch "$N"
  run threads2 "$cvsid" --threads 2 study --config "$work/study.toml" --out "$work/t2.h5" --batch "$N"
  run mpi2 "${mpi[@]}" "$cvsid" --threads 1 study --config "$work/study.toml" --out "$work/m2.h5" --batch "$N"
} >"$work/times.txt"
h5diff -q "$work/t1.h5" "$work/t2.h5" /study && h5diff -q "$work/t1.h5" "$work/m2.h5" /study ||
  { echo "study_scaling: /study datasets differ between runs" >&2; exit 1; }
echo "study_scaling: model D, 5-min protocol, $N samples, $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%Y-%m-%dT%H:%M:%SZ)"
awk 'NR == 1 { r1 = $3 }
     { printf "| %-9s | %8.1f s | %8.3f samples/s | efficiency %5.1f %% |\n", $1, $2, $3,
               ($1 == "threads1") ? 100 : 100 * $3 / (2 * r1) }' "$work/times.txt"
echo "(identical /study datasets in all three runs)"
