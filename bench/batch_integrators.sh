#!/bin/sh
# Model D, many instances (`cvsid simulate --model closed-loop --batch`), one core: CPU time and
# simulated instance-seconds per CPU second of each integrator in the same run — lanes (the fit kernel,
# consecutive instances sharing a pack's step sequence), batch (RODAS4, one instance per SIMD
# lane, each on its own steps) and cvodes (BDF per instance) — and the largest difference of
# their beat-wise readings from the cvodes run's. Instances: K2, T1, T2, R_Sar spread +-20 %.
# Usage: bench/batch_integrators.sh [BUILD_DIR [N [DURATION_S [RTOL]]]]   (default build 32 300 1e-6)
set -eu
B=${1:-build}
N=${2:-32}
D=${3:-300}
R=${4:-1e-6}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mktemp -d)
/usr/bin/python3 - "$OUT/params.csv" "$N" <<'PY'
import sys, math
n = int(sys.argv[2])
with open(sys.argv[1], "w") as f:
    f.write("instance_id,K2,T1,T2,R_Sar\n")
    for i in range(n):
        s = lambda k: 1 + 0.2 * math.sin(1.3 * i + 0.7 * k)
        f.write(f"i{i},{0.4325 * s(0)},{1.5 * s(1)},{10.0 * s(2)},{s(3)}\n")
PY
for I in lanes batch cvodes; do
  OMP_NUM_THREADS=1 /usr/bin/time -f "%U" -o "$OUT/$I.cpu" "$ROOT/$B/cli/cvsid" --threads 1 simulate --model closed-loop \
    --protocol bruce --duration "$D" --batch "$OUT/params.csv" --integrator "$I" --rtol "$R" --atol "$R" \
    --out "$OUT/$I.h5" 2> "$OUT/$I.log"
done
/usr/bin/python3 - "$OUT" "$N" "$D" <<'PY'
import sys, h5py, numpy as np
d, n, dur = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
def load(i):
    b = h5py.File(f"{d}/{i}.h5", "r")["batch"]
    o = b["observables"]
    return b["status"][()], {k: o[k][()] for k in o.keys() if k.startswith(("sbp_", "dbp_"))}
_, ref = load("cvodes")
sim_s = n * dur
print(f"{n} instances x {dur:g} s of the Bruce test")
print("| integrator | CPU s | failed | simulated s per CPU s | max reading difference from cvodes (mmHg) |")
print("|---|---|---|---|---|")
for i in ("lanes", "batch", "cvodes"):
    cpu = float(open(f"{d}/{i}.cpu").read().split()[-1])
    st, rd = load(i)
    diff = max(float(np.nanmax(np.abs(rd[k] - ref[k]))) for k in ref)
    print(f"| {i} | {cpu:.2f} | {int(np.sum(st != 0))} | {sim_s / max(cpu, 1e-9):.0f} | {diff:.2e} |")
PY
rm -rf "$OUT"
