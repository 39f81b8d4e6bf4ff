#!/bin/sh
# Wall time of one patient's fit: model D, full 17 min protocol, 5 s beat data (P00100),
# 3 free parameters (K2, T1, T2), one core. Target < 5 s.
# Usage: bench/fit_one.sh [BUILD_DIR [cvsid fit options...]]   (default build; the options are
#        added to the fit, e.g. --rtol 1e-5 --atol 1e-5 --trial-runs sens --sens-errcon off).
#        Prints wall and CPU time and the /fit summary row.
set -eu
B=${1:-build}
[ $# -gt 0 ] && shift
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mktemp -d)
printf 'patient_id,age,sex,inputs,measurements,site\nP00100,48,M,%s/data/sets/synthetic/P00100_inputs.csv,%s/data/sets/synthetic/P00100_beat.csv,ao\n' \
  "$ROOT" "$ROOT" > "$OUT/one.csv"
OMP_NUM_THREADS=1 /usr/bin/time -f 'wall %e s, CPU %U s user + %S s system, max RSS %M kB' "$ROOT/$B/cli/cvsid" fit --cohort "$OUT/one.csv" --allow-outside-files \
  --model closed-loop --parameter-set legacy-exercise --free K2,T1,T2 --threads 1 "$@" --out "$OUT/one.h5"
/usr/bin/python3 - "$OUT/one.h5" <<'PY'
import sys, h5py
f = h5py.File(sys.argv[1], "r")["fit"]
print("estimate", dict(zip(f["param_names"].asstr()[()], f["estimate"][0])))
print("status", f["status"][0], "iterations", f["iterations"][0], "simulations", f["n_simulations"][0],
      "wall_s %.1f" % f["wall_s"][0], "rmse %.3f mmHg" % f["rmse_mmHg"][0])
PY
