#!/usr/bin/python3
"""Fit the baroreflex gain K2 and time constants T1, T2 of model D to the bundled synthetic
exercise cohort (data/sets/synthetic_exercise: six patients whose true parameters are known,
simulated with docs/model.md's defaults), compare the
estimates with the truth, and plot the fits.

    python3 examples/fit_cohort.py [--until 60] [--threads 2] [--out fit_cohort]

Needs the Python package cvsid (built: PYTHONPATH=build/python; or installed). Writes
OUT/fits.h5 (the same /fit as `cvsid fit`) and PNG figures into OUT; prints a table.
60 s at rest determine K2 but hardly T1 and T2: their intervals are wide and the fit flags them
as not identifiable; fit the whole 17 min exercise test (--until 0) to pin them down.
"""
import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")

import cvsid  # noqa: E402
from cvsid import plots  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
COHORT = os.path.join(HERE, "..", "data", "sets", "synthetic_exercise", "patients.csv")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--until", type=float, default=60.0, help="fit the readings up to this time, s (0: all)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="fit_cohort", help="output directory")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    fit = cvsid.fit(COHORT, free=["K2", "T1", "T2"], until=a.until or None, threads=a.threads,
                    out=os.path.join(a.out, "fits.h5"))
    t = fit.table
    # The cohort's truth (each patient's *_meta.json) beside the estimates.
    data_dir = os.path.dirname(COHORT)
    for p in ("K2", "T1", "T2"):
        t[f"{p}_true"] = [json.load(open(os.path.join(data_dir, f"{pid}_meta.json")))["truth"][p] for pid in t["patient_id"]]
    t["K2_in_ci"] = (t["K2_lo"] <= t["K2_true"]) & (t["K2_true"] <= t["K2_hi"])
    cols = ["patient_id", "age", "sex", "status", "rmse_mmHg", "K2", "K2_lo", "K2_hi", "K2_true", "K2_in_ci",
            "T1_identifiable", "T2_identifiable"]
    print(t[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(f"K2 within its 95% interval for {int(t['K2_in_ci'].sum())} of {len(t)} patients")

    figures = (plots.fit_traces(fit.traces, t) + plots.fit_estimates(t) + plots.fit_vs_age(t)
               + plots.fit_correlation(fit.correlation) + plots.fit_starts(fit.starts))
    for name, fig in figures:
        path = os.path.join(a.out, name)
        fig.savefig(path, dpi=110)
        print(path)
    # The file holds the same: the readers give the same table.
    again = cvsid.read_fit(os.path.join(a.out, "fits.h5"))
    assert (again["K2"].to_numpy() == fit.table["K2"].to_numpy()).all()


if __name__ == "__main__":
    main()
