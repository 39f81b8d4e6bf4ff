#!/usr/bin/python3
"""Population fit vs per-patient fits on the synthetic population with known truth
(data/sets/population/generate.py): recovery of the age slope and sex effect of ln K2 and of the
random-effect sd. Prints one table (docs/benchmarks.md, "Population fits").

    /usr/bin/python3 bench/population_synthetic.py build 200 pop200 [K2,k_v [k_v]]

N patients in DIR (generated there if missing). Per-patient fits free the first set (default
K2,k_v, the free set of today's UCI fits: two parameters from four readings); the population fit
has K2 random with the age and sex terms and the second set shared (default k_v; "" for none).
"""
import csv
import math
import os
import subprocess
import sys
import time

import h5py
import numpy as np

Z95 = 1.959963984540054


def run(cmd):
    t0 = time.time()
    subprocess.run(cmd, check=True)
    return time.time() - t0


def main():
    build, n, work = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    pp_free = sys.argv[4] if len(sys.argv) > 4 else "K2,k_v"
    pop_fixed = sys.argv[5] if len(sys.argv) > 5 else "k_v"
    cvsid = os.path.join(build, "cli", "cvsid")
    here = os.path.dirname(os.path.abspath(__file__))
    if not os.path.exists(os.path.join(work, "patients.csv")):
        run(["/usr/bin/python3", os.path.join(here, "..", "data", "sets", "population", "generate.py"), "--cvsid", cvsid,
             "--out", work, "--n", str(n)])
    truth = {}
    with open(os.path.join(work, "truth.csv")) as f:
        head = f.readline()
        for kv in head.strip().strip('"# ').split(", "):
            k, v = kv.split(" = ")
            truth[k] = float(v)
    pop = os.path.join(work, "pop.h5")
    pp = os.path.join(work, "per_patient.h5")
    wall_pop = run([cvsid, "--threads", "2", "fit", "--population", "--cohort", os.path.join(work, "patients.csv"),
                    "--random", "K2", "--covariates", "K2: age, sex", "--out", pop, "--force"] +
                   (["--fixed", pop_fixed] if pop_fixed else []))
    wall_pp = run([cvsid, "--threads", "2", "fit", "--cohort", os.path.join(work, "patients.csv"), "--model",
                   "closed-loop", "--free", pp_free, "--out", pp, "--force"])
    with h5py.File(pop) as f:
        g = f["population"]
        names = [s.decode() for s in g["theta_names"][()]]
        th, se = g["theta"][()], g["theta_se"][()]
        omega, omega_se = g["omega"][0], g["omega_se"][0]
        sigma = g["sigma_mmHg"][()]
        shrink = g["shrinkage"][0]
        sims, iters = g.attrs["n_simulations"], g.attrs["outer_iterations"]
        it_wall = g["outer_wall_s"][()]
    with h5py.File(pp) as f:
        k2 = f["fit/estimate"][()][:, 0]
        lo, hi = f["fit/ci95_low"][()][:, 0], f["fit/ci95_high"][()][:, 0]
        age = f["fit/age"][()]
        sex = np.array([s.decode() for s in f["fit/sex"][()]])
        st = f["fit/status"][()]
        est = f["fit/estimate"][()]
        at_bound = int(np.sum(np.any((est <= 0.1001 * np.array([0.48, 1.0])[:est.shape[1]]) |
                                     (est >= 9.99 * np.array([0.48, 1.0])[:est.shape[1]]), axis=1)))
        pp_sims = int(f["fit/n_simulations"][()].sum())
    ok = st < 2
    X = np.column_stack([np.ones(ok.sum()), age[ok] - 40, (sex[ok] == "F").astype(float)])
    y = np.log(k2[ok])
    b, res, *_ = np.linalg.lstsq(X, y, rcond=None)
    s2 = float(np.sum((y - X @ b) ** 2) / (len(y) - 3))
    bse = np.sqrt(np.diag(s2 * np.linalg.inv(X.T @ X)))
    sd_resid = math.sqrt(s2)
    print("| quantity | truth | population fit (95 % CI) | per-patient fits + OLS (95 % CI) |")
    print("|---|---|---|---|")
    for key, name, j in (("theta_age", "K2:age", 1), ("theta_sex", "K2:sex", 2), ("theta0", "K2:intercept", 0)):
        i = names.index(name)
        print("| %s | %.4g | %.4g (%.4g .. %.4g)%s | %.4g (%.4g .. %.4g)%s |" % (
            key, truth[key], th[i], th[i] - Z95 * se[i], th[i] + Z95 * se[i],
            "" if abs(th[i] - truth[key]) <= Z95 * se[i] else " MISSED", b[j], b[j] - Z95 * bse[j], b[j] + Z95 * bse[j],
            "" if abs(b[j] - truth[key]) <= Z95 * bse[j] else " MISSED"))
    print("| omega (sd of ln K2) | %.3g | %.3g +- %.2g (%+.0f %%) | residual sd of ln K2-hat %.3g |" % (
        truth["omega"], omega, omega_se, 100 * (omega / truth["omega"] - 1), sd_resid))
    print("| sigma (mmHg) | %.3g | %.3g | |" % (truth["sigma"], sigma[0]))
    print("\npopulation: %d outer iterations, %d simulations, %.0f s wall (%s s per iteration), shrinkage %.2f" % (
        iters, sims, wall_pop, ", ".join("%.0f" % w for w in it_wall), shrink))
    print("per-patient (--free %s): %d simulations, %.0f s wall, %d of %d with an estimate at a bound, %d usable" % (
        pp_free, pp_sims, wall_pp, at_bound, len(k2), ok.sum()))
    print("population (--random K2 --fixed %s): %s" % (pop_fixed or "none", ", ".join(
        "%s %.4g +- %.2g" % (nm, th[i], se[i]) for i, nm in enumerate(names) if not nm.startswith("K2:"))))


if __name__ == "__main__":
    main()
