#!/bin/sh
# Cohort fit throughput with 1 and 2 threads (issue 6 item 7): the bundled synthetic cohort
# (6 patients, 5 s beat data, --free K2,T1,T2), readings up to UNTIL_S seconds, fitted once
# with --threads 1 and once with --threads 2 in the same run. Prints wall time, patients per
# hour and the 2-thread speed-up, and checks that both runs give identical estimates (each
# patient's fit is serial and its own: threads change the schedule, not the numbers).
# Run it on an otherwise idle machine; the ratio is what to compare.
# Usage: bench/fit_throughput.sh [BUILD_DIR] [UNTIL_S]   (defaults build, 120)
set -eu
B=${1:-build}; U=${2:-120}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mktemp -d)
for t in 1 2; do
  start=$(date +%s.%N)
  "$ROOT/$B/cli/cvsid" fit --cohort "$ROOT/data/sets/synthetic/patients.csv" --model closed-loop --parameter-set legacy-exercise --free K2,T1,T2 \
    --until "$U" --threads "$t" --out "$OUT/t$t.h5" 2> "$OUT/t$t.log"
  end=$(date +%s.%N)
  echo "$t $start $end" >> "$OUT/times"
done
/usr/bin/python3 - "$OUT" <<'PY'
import sys, h5py, numpy as np
out = sys.argv[1]
wall = {}
for line in open(f"{out}/times"):
    t, a, b = line.split()
    wall[int(t)] = float(b) - float(a)
est = {t: h5py.File(f"{out}/t{t}.h5", "r")["fit/estimate"][()] for t in (1, 2)}
st = h5py.File(f"{out}/t1.h5", "r")["fit/status"][()]
n = est[1].shape[0]
for t in (1, 2):
    print(f"threads {t}: {wall[t]:.1f} s wall for {n} patients, {3600 * n / wall[t]:.1f} patients/hour")
print(f"2-thread speed-up {wall[1] / wall[2]:.2f}x; status {st.tolist()}; "
      f"estimates identical: {bool(np.array_equal(est[1], est[2], equal_nan=True))}")
PY
