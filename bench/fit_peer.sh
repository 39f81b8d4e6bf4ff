#!/bin/sh
# "Fit one patient with model D": cvsid against its SciPy peer (bench/peers/closed_loop_scipy.py).
# The same problem for both: patient P00100 (5 s beat data, aortic site, sigma 3 mmHg), readings
# with time <= UNTIL_S, free K2, T1, T2 in log space from docs/model.md's defaults (0.48, 4, 10), bounds
# [default/10, default*10], rtol = atol = 1e-6. cvsid: `cvsid fit` (Ceres Levenberg-Marquardt,
# Jacobian from CVODES forward sensitivities, BDF). Peer: scipy.optimize.least_squares (trf,
# '2-point' finite-difference Jacobian) on solve_ivp (Radau, analytic ODE Jacobian).
# Both run one after the other in this invocation, on the same machine, on one core each
# (--threads 1, OMP/BLAS threads 1); wall times are the processes' own (/usr/bin/time, start-up
# included) and each fit's internal wall_s. The summary gives both estimates, both wall times,
# simulations / function evaluations, and the ratio peer_wall / cvsid_wall.
# Usage: bench/fit_peer.sh [BUILD_DIR] [UNTIL_S]   (defaults build, 120).
#        PEER_ARGS="--method LSODA" bench/fit_peer.sh ...  passes extra flags to the peer.
set -eu
B=${1:-build}
UNTIL=${2:-120}
PEER_ARGS=${PEER_ARGS:-}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mktemp -d)
# One-patient cohort manifest as bench/fit_one.sh, plus sigma_mmHg = 3 (the data's noise sd) so
# cvsid's residuals are (model - data)/3 mmHg like the peer's and the two costs compare.
printf 'patient_id,age,sex,inputs,measurements,site,sigma_mmHg\nP00100,48,M,%s/data/sets/synthetic/P00100_inputs.csv,%s/data/sets/synthetic/P00100_beat.csv,ao,3\n' \
  "$ROOT" "$ROOT" > "$OUT/one.csv"

echo "== cvsid fit (until $UNTIL s)" >&2
OMP_NUM_THREADS=1 /usr/bin/time -f '%e' -o "$OUT/cvsid.time" "$ROOT/$B/cli/cvsid" fit --cohort "$OUT/one.csv" --allow-outside-files \
  --model closed-loop --parameter-set legacy-exercise --free K2,T1,T2 --threads 1 --until "$UNTIL" --out "$OUT/one.h5"

echo "== SciPy peer (until $UNTIL s) $PEER_ARGS" >&2
# shellcheck disable=SC2086  # PEER_ARGS is a list of flags
OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 /usr/bin/time -f '%e' -o "$OUT/peer.time" \
  /usr/bin/python3 "$ROOT/bench/peers/closed_loop_scipy.py" --until "$UNTIL" $PEER_ARGS --json > "$OUT/peer.json"

/usr/bin/python3 - "$OUT" "$UNTIL" <<'PY'
import json, sys, h5py
out, until = sys.argv[1], sys.argv[2]
wall = lambda name: float(open(f"{out}/{name}.time").read().split()[-1])
f = h5py.File(f"{out}/one.h5", "r")["fit"]
c_est = dict(zip(f["param_names"].asstr()[()], f["estimate"][0].tolist()))
pe = json.load(open(f"{out}/peer.json"))
cw, pw = wall("cvsid"), wall("peer")
fmt = lambda e: ", ".join(f"{k}={e[k]:.4f}" for k in ("K2", "T1", "T2"))
print(f"fit one patient (P00100, model D, free K2,T1,T2, readings <= {until} s: {pe['n_readings']} readings, "
      f"{2 * pe['n_readings']} residuals), one core each, same machine, same invocation")
print(f"truth      K2=0.4325, T1=3.0823, T2=10.9338")
print(f"cvsid      {fmt(c_est)}  cost {f['cost'][0]:.4f}  status {f['status'][0]} ({f['message'].asstr()[0]})")
print(f"           iterations {f['iterations'][0]}, simulations {f['n_simulations'][0]} (plain and with sensitivities: --trial-runs), "
      f"fit wall_s {f['wall_s'][0]:.2f}, process wall {cw:.2f} s")
print(f"peer       {fmt(pe['estimate'])}  cost {pe['cost']:.4f}  status {pe['status']} ({pe['message']})")
print(f"           {pe['fit_method']} nfev {pe['nfev']}, njev {pe['njev']}, simulations {pe['n_simulations']} "
      f"({pe['method']}, diff_step {pe['diff_step']}), fit wall_s {pe['wall_s']:.2f}, process wall {pw:.2f} s")
print(f"ratio peer_wall / cvsid_wall = {pw / cw:.1f} (process), {pe['wall_s'] / f['wall_s'][0]:.1f} (fit wall_s)")
PY
rm -rf "$OUT"
