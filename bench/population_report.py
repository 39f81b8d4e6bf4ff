#!/usr/bin/python3
"""Summary of a population fit (/population of `cvsid fit --population`, docs/schema.md) for
docs/benchmarks.md: the free-set selection table, the population parameters with 95 %
intervals, the random-effect sd and shrinkage, the median individual RMSE, and how the
individual predictions follow the change from the first reading (rest) to the last (peak) of
each patient, against the recorded change, and the UCI targets of README "Fit a cohort":
residual sd, the RMSE of the individual and population predictions per reading kind (rest/peak x
SBP/DBP), the width of the predicted SBP response's 10-90 % range against the recorded one, the
median DBP response, and (with --vpc) the VPC coverage per kind.

    /usr/bin/python3 bench/population_report.py uci_pop.h5
"""
import math
import sys

import h5py
import numpy as np


def strings(ds):
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def main():
    with h5py.File(sys.argv[1]) as f:
        g = f["population"]
        a = g.attrs
        print("converged %d after %d outer iterations, %d simulations, %.0f s wall; %s" % (
            a["converged"], a["outer_iterations"], a["n_simulations"], a["wall_s"], a["message"].decode()
            if isinstance(a["message"], bytes) else a["message"]))
        print("-2LL %.2f, AIC %.2f, BIC %.2f, %d of %d patients, %d readings" % (
            a["m2ll"], a["aic"], a["bic"], a["n_patients_used"], a["n_patients"], a["n_obs"]))
        print("outer iterations (s): " + ", ".join("%.0f" % w for w in g["outer_wall_s"][()]) +
              "; halvings " + ", ".join(str(h) for h in g["step_halvings"][()]))
        if "selection" in g:
            s = g["selection"]
            print("\n| candidate | k | -2LL | AIC | AICc | BIC |")
            print("|---|---|---|---|---|---|")
            for c, k, m, aic, aicc, bic in zip(strings(s["candidate"]), s["n_params"][()], s["m2ll"][()], s["aic"][()],
                                                s["aicc"][()], s["bic"][()]):
                print("| %s | %d | %.2f | %.2f | %.2f | %.2f |" % (c, k, m, aic, aicc, bic))
            if "lrt_smaller" in s:
                for sm, lg, df, st, p in zip(strings(s["lrt_smaller"]), strings(s["lrt_larger"]), s["lrt_df"][()],
                                             s["lrt_statistic"][()], s["lrt_p_value"][()]):
                    print("LRT %s vs %s: chi2 %.2f, df %d, p %.3g" % (sm, lg, st, df, p))
            print("chosen (lowest AIC): %s" % s.attrs["chosen"].decode() if isinstance(s.attrs["chosen"], bytes)
                  else s.attrs["chosen"])
        print("\n| parameter | estimate | 95 % CI |")
        print("|---|---|---|")
        for n, t, lo, hi in zip(strings(g["theta_names"]), g["theta"][()], g["theta_ci95_low"][()], g["theta_ci95_high"][()]):
            extra = " (value %.4g)" % math.exp(t) if ":" not in n or n.endswith(":intercept") else ""
            print("| %s | %.4g%s | %.4g .. %.4g |" % (n, t, extra, lo, hi))
        for n, w, lo, hi, sh in zip(strings(g["random_names"]), g["omega"][()], g["omega_ci95_low"][()],
                                    g["omega_ci95_high"][()], g["shrinkage"][()]):
            print("| omega(%s) | %.3g | %.3g .. %.3g | shrinkage %.2f" % (n, w, lo, hi, sh))
        sg = g["sigma_mmHg"][()]
        print("| sigma (mmHg) | %.3g | %.3g .. %.3g |" % (sg[0], sg[2], sg[3]))
        p = g["patients"]
        rmse = p["rmse_mmHg"][()]
        print("\nmedian individual RMSE %.1f mmHg (10-90 %%: %.1f .. %.1f)" % (
            np.nanmedian(rmse), np.nanpercentile(rmse, 10), np.nanpercentile(rmse, 90)))
        r = g["readings"]
        idx, kind, t = r["patient_index"][()], np.array(strings(r["kind"])), r["time_s"][()]
        obs, ipred, pred = r["observed"][()], r["ipred"][()], r["pred"][()]
        vpc = None
        if "diagnostics/vpc" in g:
            d = g["diagnostics"]
            vpc = (d["vpc_bin"][()], strings(d["vpc/kind"]), d["vpc/stage"][()], d["vpc/inside90"][()],
                   d["vpc/n_obs"][()], d["vpc"].attrs["coverage90"], d["vpc"].attrs["replicates"])
        sigma = sg[0]
    # Change from the first reading (rest) to the last (peak) of each patient.
    rows = {"SBP": [], "DBP": []}
    for i in np.unique(idx):
        for k in rows:
            m = (idx == i) & (kind == k)
            if m.sum() < 2:
                continue
            first, last = np.argmin(np.where(m, t, np.inf)), np.argmax(np.where(m, t, -np.inf))
            rows[k].append((obs[last] - obs[first], ipred[last] - ipred[first], pred[last] - pred[first]))
    print("\n| peak - rest (mmHg) | recorded median (10-90 %) | individual prediction | population prediction | falls: recorded / individual |")
    print("|---|---|---|---|---|")
    for k, v in rows.items():
        v = np.array(v)
        q = lambda x: "%+.0f (%+.0f .. %+.0f)" % (np.median(x), np.percentile(x, 10), np.percentile(x, 90))
        print("| %s | %s | %s | %s | %d / %d of %d |" % (k, q(v[:, 0]), q(v[:, 1]), q(v[:, 2]), np.sum(v[:, 0] < 0),
                                                       np.sum(v[:, 1] < 0), len(v)))
    targets(rows, idx, kind, t, obs, ipred, pred, sigma, vpc)


def width(x):
    return np.percentile(x, 90) - np.percentile(x, 10)


def targets(rows, idx, kind, t, obs, ipred, pred, sigma, vpc):
    """The UCI targets of README "Fit a cohort", each with its number and met / not met."""
    sbp, dbp = np.array(rows["SBP"]), np.array(rows["DBP"])
    spread = width(sbp[:, 1]) / width(sbp[:, 0])
    dbp_gap = np.median(dbp[:, 1]) - np.median(dbp[:, 0])
    met = lambda ok: "met" if ok else "not met"
    print("\n| target | value | |")
    print("|---|---|---|")
    print("| residual sd <= 9 mmHg | %.1f mmHg | %s |" % (sigma, met(sigma <= 9)))
    print("| SBP response 10-90 %% width, individual / recorded >= 0.8 | %.0f / %.0f mmHg = %.2f | %s |" % (
        width(sbp[:, 1]), width(sbp[:, 0]), spread, met(spread >= 0.8)))
    print("| DBP response median within 3 mmHg of the recorded | %+.1f vs %+.1f mmHg | %s |" % (
        np.median(dbp[:, 1]), np.median(dbp[:, 0]), met(abs(dbp_gap) <= 3)))
    # Rest: each patient's first reading time, peak: its last.
    first = np.zeros(len(t), bool)
    for i in np.unique(idx):
        m = idx == i
        first[m] = t[m] == t[m].min()
    print("\n| reading | n | RMSE individual (mmHg) | RMSE population (mmHg) |")
    print("|---|---|---|---|")
    for stage, sel in (("rest", first), ("peak", ~first)):
        for k in ("SBP", "DBP"):
            m = sel & (kind == k) & np.isfinite(ipred)
            rm = lambda p: math.sqrt(np.mean((p[m] - obs[m]) ** 2))
            print("| %s %s | %d | %.1f | %.1f |" % (stage, k, m.sum(), rm(ipred), rm(pred)))
    if vpc is not None:
        vbin, vkind, vstage, inside, nobs, cover, reps = vpc
        print("\nVPC (%d replicates): %.1f %% of the readings inside their 90 %% interval (target 85-95 %%: %s)" % (
            reps, 100 * cover, met(0.85 <= cover <= 0.95)))
        for b in range(len(vkind)):
            print("  %s %s: %.1f %% of %d" % ("rest" if vstage[b] == 0 else "peak", vkind[b], 100 * inside[b], nobs[b]))


if __name__ == "__main__":
    main()
