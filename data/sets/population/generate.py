#!/usr/bin/python3
"""Synthetic population with known truth for `cvsid fit --population` (data/sets/population/README.md).

N patients (default 200), ages uniform over 25-75, alternately men and women, a UCI-like
exercise test (rest 0-120 s with a cuff reading at 60 s; HR and workload ramp linearly to the
peak at 480 s, cuff reading at 480 s; HR from a resting 60-80 bpm to 85 % of 220 - age), model D
with
    ln K2 = theta0 + theta_age (age - 40) + theta_sex [female] + eta,   eta ~ N(0, omega^2)
and every other parameter at its docs/model.md value; readings are the engine's
(`cvsid simulate --model closed-loop`, beat-wise SBP/DBP at the aorta) plus N(0, sigma^2) noise.
Seeded: the same seed gives the same files.

    /usr/bin/python3 data/sets/population/generate.py --cvsid build/cli/cvsid --out pop200
    cvsid fit --population --cohort pop200/patients.csv --random K2 --covariates "K2: age, sex" --out pop.h5

--correlated: two correlated random effects, K2 (as above) and k_w (typical value 3.25, the
docs/model.md value, no covariate), each sd 0.3, correlation 0.5:
    (eta_K2, eta_k_w) = L z,  z ~ N(0, I),  L = [[0.3, 0], [0.15, 0.3 sqrt(0.75)]]  (L L' = Omega)
    cvsid fit --population --cohort popc/patients.csv --random K2,k_w --omega full --covariates "K2: age, sex" --out popc.h5
"""
import argparse
import csv
import math
import os
import subprocess
import tempfile

import h5py
import numpy as np

TRUTH = {"theta0": math.log(0.48), "theta_age": -0.02, "theta_sex": -0.3, "omega": 0.3, "sigma": 5.0}
# --correlated: k_w random too (docs/model.md value 3.25), sds 0.3 and 0.3, correlation 0.5.
CORRELATED = {"k_w0": 3.25, "omega_k_w": 0.3, "correlation": 0.5}
REST_S, READ_REST_S, PEAK_S = 120.0, 60.0, 480.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cvsid", required=True, help="the cvsid executable")
    ap.add_argument("--out", required=True, help="output directory (created)")
    ap.add_argument("--n", type=int, default=200, help="patients (default 200)")
    ap.add_argument("--seed", type=int, default=20261217)
    ap.add_argument("--correlated", action="store_true",
                    help="K2 and k_w random, sds 0.3, correlation 0.5 (see above)")
    a = ap.parse_args()
    truth = dict(TRUTH, **CORRELATED) if a.correlated else TRUTH
    r = CORRELATED["correlation"]
    chol = np.array([[TRUTH["omega"], 0.0],
                     [r * CORRELATED["omega_k_w"], math.sqrt(1 - r * r) * CORRELATED["omega_k_w"]]])
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    rows, truth_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.n):
            pid = "S%04d" % (i + 1)
            age = 25 + 50 * (i + rng.uniform()) / a.n
            female = i % 2
            if a.correlated:
                eta, eta_kw = chol @ rng.standard_normal(2)
            else:
                eta, eta_kw = TRUTH["omega"] * rng.standard_normal(), None
            ln_k2 = TRUTH["theta0"] + TRUTH["theta_age"] * (age - 40) + TRUTH["theta_sex"] * female + eta
            sets = ["--set", "K2=%.17g" % math.exp(ln_k2)]
            if a.correlated:
                sets += ["--set", "k_w=%.17g" % (CORRELATED["k_w0"] * math.exp(eta_kw))]
            hr_rest, hr_peak = 60 + 20 * rng.uniform(), 0.85 * (220 - age)
            t = np.arange(0.0, PEAK_S + 0.5, 1.0)
            w = np.clip((t - REST_S) / (PEAK_S - REST_S), 0, 1)
            hr = hr_rest + (hr_peak - hr_rest) * w
            inputs = "%s_inputs.csv" % pid
            with open(os.path.join(a.out, inputs), "w") as f:
                f.write("time_s,hr_bpm,workload\n")
                for x, h, v in zip(t, hr, w):
                    f.write("%.1f,%.3f,%.5f\n" % (x, h, v))
            h5 = os.path.join(tmp, pid + ".h5")
            subprocess.run([a.cvsid, "simulate", "--model", "closed-loop", "--inputs", os.path.join(a.out, inputs),
                            *sets, "--reading-every", "%g" % READ_REST_S,
                            "--duration", "%g" % PEAK_S, "--out", h5], check=True, capture_output=True)
            with h5py.File(h5) as f:
                rt = f["simulation/reading_time_s"][()]
                sbp, dbp = f["simulation/observables/sbp_ao"][()], f["simulation/observables/dbp_ao"][()]
            meas = "%s_measurements.csv" % pid
            with open(os.path.join(a.out, meas), "w") as f:
                f.write("time_s,sbp_mmHg,dbp_mmHg\n")
                for tr in (READ_REST_S, PEAK_S):
                    k = int(np.argmin(np.abs(rt - tr)))
                    assert abs(rt[k] - tr) < 1e-9, "no reading at %g s" % tr
                    f.write("%.1f,%.2f,%.2f\n" % (tr, sbp[k] + TRUTH["sigma"] * rng.standard_normal(),
                                                  dbp[k] + TRUTH["sigma"] * rng.standard_normal()))
            rows.append([pid, "%.2f" % age, "F" if female else "M", inputs, meas, "ao"])
            row = [pid, "%.2f" % age, "F" if female else "M", "%.6f" % math.exp(ln_k2), "%.6f" % eta]
            if a.correlated:
                row += ["%.6f" % (CORRELATED["k_w0"] * math.exp(eta_kw)), "%.6f" % eta_kw]
            truth_rows.append(row)
    with open(os.path.join(a.out, "patients.csv"), "w", newline="") as f:
        csv.writer(f).writerows([["patient_id", "age", "sex", "inputs", "measurements", "site"]] + rows)
    with open(os.path.join(a.out, "truth.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["# " + ", ".join("%s = %g" % kv for kv in truth.items())])
        header = ["patient_id", "age", "sex", "K2", "eta"] + (["k_w", "eta_k_w"] if a.correlated else [])
        w.writerows([header] + truth_rows)
    print("%d patients -> %s" % (a.n, os.path.join(a.out, "patients.csv")))


if __name__ == "__main__":
    main()
