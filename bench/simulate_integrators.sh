#!/bin/sh
# Model D simulated beats per second of CPU, one core, for each integrator in the same run:
# `cvsid simulate --model closed-loop` over a protocol (default the 17 min Bruce test) with
# --integrator lanes (the fit kernel, the default), batch (RODAS4, state-decided right-hand
# side) and cvodes (BDF), at the same tolerance, and the largest difference of their beat-wise
# readings from the cvodes run's.
# Usage: bench/simulate_integrators.sh [BUILD_DIR [PROTOCOL [RTOL]]]   (default build bruce 1e-6)
set -eu
B=${1:-build}
P=${2:-bruce}
R=${3:-1e-6}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mktemp -d)
for I in lanes batch cvodes; do
  OMP_NUM_THREADS=1 /usr/bin/time -f "%U" -o "$OUT/$I.cpu" "$ROOT/$B/cli/cvsid" simulate --model closed-loop \
    --protocol "$P" --integrator "$I" --rtol "$R" --atol "$R" --out "$OUT/$I.h5" 2> "$OUT/$I.log"
done
/usr/bin/python3 - "$OUT" <<'PY'
import sys, h5py, numpy as np
d = sys.argv[1]
def load(i):
    s = h5py.File(f"{d}/{i}.h5", "r")["simulation"]
    t = s["time_s"][()]
    hr = s["observables/hr"][()]
    beats = float(np.sum(0.5 * (hr[1:] + hr[:-1]) * np.diff(t)) / 60.0)
    o = s["observables"]
    return beats, {k: o[k][()] for k in o.keys() if k.startswith(("sbp_", "dbp_"))}
ref_beats, ref = load("cvodes")
print("| integrator | CPU s | beats | beats per CPU s | max reading difference from cvodes (mmHg) |")
print("|---|---|---|---|---|")
for i in ("lanes", "batch", "cvodes"):
    cpu = float(open(f"{d}/{i}.cpu").read().split()[-1])
    beats, rd = load(i)
    diff = max(float(np.nanmax(np.abs(rd[k] - ref[k]))) for k in ref)
    print(f"| {i} | {cpu:.2f} | {beats:.0f} | {beats / max(cpu, 1e-9):.0f} | {diff:.2e} |")
PY
rm -rf "$OUT"
