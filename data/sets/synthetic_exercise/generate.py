#!/usr/bin/python3
"""The bundled exercise cohort (data/sets/synthetic_exercise/PROVENANCE.md): the six patients of
data/sets/synthetic (same ages, sexes, inputs and true K1, T1, K2, T2 from their *_meta.json),
simulated with docs/model.md's current defaults, whose exercise response follows the published
ranges (docs/model.md "Exercise response on the Bruce test").

Readings are the engine's own (`cvsid simulate --model closed-loop`, beat-wise SBP/DBP at the
aorta every 5 s from 10 s, CVODES at rtol = atol = 1e-8), rounded to 4 decimals (*_clean.csv); the
beat files add N(0, 3^2) and the cuff files (every 60 s) N(0, 5^2) mmHg noise, rounded to 2 and 1
decimals as the conformance cohort's. Seeded: the same seed and engine give the same files.

    /usr/bin/python3 data/sets/synthetic_exercise/generate.py --cvsid build/cli/cvsid --out data/sets/synthetic_exercise
"""
import argparse
import json
import os
import shutil
import subprocess
import tempfile

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(os.path.dirname(HERE), "synthetic")
PATIENTS = ["P00100", "P00101", "P00102", "P00103", "P00104", "P00105"]
BEAT_SD, CUFF_SD = 3.0, 5.0  # mmHg, as data/sets/synthetic


def simulate(cvsid, inputs, truth, out):
    cmd = [cvsid, "simulate", "--model", "closed-loop", "--inputs", inputs, "--integrator", "cvodes", "--rtol", "1e-8",
           "--atol", "1e-8", "--reading-every", "5", "--sample-every", "10", "--out", out]
    for k in ("K1", "T1", "K2", "T2"):
        cmd += ["--set", "%s=%.17g" % (k, truth[k])]
    subprocess.run(cmd, check=True, capture_output=True)
    with h5py.File(out) as f:
        g = f["simulation"]
        return g["reading_time_s"][()], g["observables/sbp_ao"][()], g["observables/dbp_ao"][()]


def write(path, t, sbp, dbp, fmt):
    with open(path, "w") as f:
        f.write("time_s,sbp_mmHg,dbp_mmHg\n")
        for x, s, d in zip(t, sbp, dbp):
            f.write(("%.1f," + fmt + "," + fmt + "\n") % (x, s, d))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cvsid", required=True, help="the cvsid executable")
    ap.add_argument("--out", required=True, help="output directory (created)")
    ap.add_argument("--seed", type=int, default=20261222)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    manifests = {"beat": [], "cuff": [], "clean": []}
    with tempfile.TemporaryDirectory() as tmp:
        for pid in PATIENTS:
            with open(os.path.join(SOURCE, pid + "_meta.json")) as f:
                meta = json.load(f)
            inputs = pid + "_inputs.csv"
            shutil.copyfile(os.path.join(SOURCE, inputs), os.path.join(a.out, inputs))
            with open(os.path.join(a.out, pid + "_meta.json"), "w") as f:
                json.dump(meta, f, indent=1)
            t, sbp, dbp = simulate(a.cvsid, os.path.join(a.out, inputs), meta["truth"], os.path.join(tmp, pid + ".h5"))
            keep = t >= 10.0
            t, sbp, dbp = t[keep], sbp[keep], dbp[keep]
            write(os.path.join(a.out, pid + "_clean.csv"), t, sbp, dbp, "%.4f")
            write(os.path.join(a.out, pid + "_beat.csv"), t, sbp + BEAT_SD * rng.standard_normal(len(t)),
                  dbp + BEAT_SD * rng.standard_normal(len(t)), "%.2f")
            cuff = np.isclose(np.mod(t, 60.0), 0.0)
            tc = t[cuff]
            write(os.path.join(a.out, pid + "_cuff.csv"), tc, sbp[cuff] + CUFF_SD * rng.standard_normal(len(tc)),
                  dbp[cuff] + CUFF_SD * rng.standard_normal(len(tc)), "%.1f")
            for kind in manifests:
                manifests[kind].append("%s,%d,%s,%s,%s_%s.csv,ao\n" % (pid, meta["age"], meta["sex"], inputs, pid, kind))
    for kind, name in (("beat", "patients.csv"), ("cuff", "patients_cuff.csv"), ("clean", "patients_clean.csv")):
        with open(os.path.join(a.out, name), "w") as f:
            f.write("patient_id,age,sex,inputs,measurements,site\n")
            f.writelines(manifests[kind])


if __name__ == "__main__":
    main()
