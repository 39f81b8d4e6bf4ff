#!/bin/sh
# Issue 6 (c)/(e) on the bundled synthetic cohort (6 patients, full 17 min protocol), too slow
# for the CI test budget: fits K2, T1, T2 on the 5 s beat data and on the 60 s cuff data, with
# profiles on the cuff data when PROFILE=1 (16 re-optimisations per parameter; without them the non-identifiable
# flag is the Wald rule: the 95 % interval leaves the bounds), then checks against the truth in <id>_meta.json:
#   beat: K2 within 10% for >= 5 of 6; every parameter's 95% interval covers the truth >= 5 of 6
#   cuff: K2's interval covers the truth >= 5 of 6; T1, T2 flagged non-identifiable.
# Usage: bench/fit_cohort.sh [BUILD_DIR] [THREADS] [UNTIL_S]   (defaults build, 2, full protocol)
set -eu
B=${1:-build}; T=${2:-2}; U=${3:-}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
S=$ROOT/data/sets/synthetic
OUT=${OUT:-$(mktemp -d)}
UNTIL=${U:+--until $U}
time "$ROOT/$B/cli/cvsid" fit --cohort "$S/patients.csv" --model closed-loop --parameter-set legacy-exercise --free K2,T1,T2 --threads "$T" $UNTIL --out "$OUT/beat.h5"
time "$ROOT/$B/cli/cvsid" fit --cohort "$S/patients_cuff.csv" --model closed-loop --parameter-set legacy-exercise --free K2,T1,T2 ${PROFILE:+--profile} --threads "$T" $UNTIL --out "$OUT/cuff.h5"
/usr/bin/python3 - "$S" "$OUT/beat.h5" "$OUT/cuff.h5" <<'PY'
import sys, json, h5py, numpy as np
S, beat, cuff = sys.argv[1:]
def load(path):
    f = h5py.File(path, "r")["fit"]
    names = list(f["param_names"].asstr()[()]); ids = list(f["patient_id"].asstr()[()])
    truth = np.array([[json.load(open(f"{S}/{i}_meta.json"))["truth"][n] for n in names] for i in ids])
    return names, ids, truth, f["estimate"][()], f["ci95_low"][()], f["ci95_high"][()], f["identifiable"][()], f["status"][()], f["wall_s"][()]
for label, path in (("beat", beat), ("cuff", cuff)):
    names, ids, truth, est, lo, hi, ident, status, wall = load(path)
    cover = (lo <= truth) & (truth <= hi)
    print(f"{label}: status {status.tolist()}, wall per patient {np.round(wall, 1).tolist()} s")
    for j, n in enumerate(names):
        rel = est[:, j] / truth[:, j] - 1
        print(f"  {n}: rel err {np.round(rel, 3).tolist()}  within10% {int((abs(rel) < 0.1).sum())}/6  "
              f"CI covers {int(cover[:, j].sum())}/6  identifiable {ident[:, j].tolist()}")
PY
