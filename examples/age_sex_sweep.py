#!/usr/bin/python3
"""The age and sex sweep of studies/examples/age_sex.toml (model D on a Bruce treadmill test,
the baroreflex gain K2 falling with age, lower in women under 50), run from Python and analysed
with pandas: peak exercise SBP by age and sex, its slope per decade, and a figure.

    python3 examples/age_sex_sweep.py [--threads 2] [--short] [--out age_sex]

--short runs a shortened test (30 s stages, 4 ages) in seconds instead of the full 13 ages x
17 min. Needs the Python package cvsid (built: PYTHONPATH=build/python; or installed).
"""
import argparse
import os

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

import cvsid  # noqa: E402
from cvsid import plots  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "studies", "examples", "age_sex.toml")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--short", action="store_true", help="30 s stages and 4 ages (a quick check)")
    ap.add_argument("--out", default="age_sex", help="output directory")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    text = open(CONFIG).read()
    if a.short:
        text = text.replace('builtin = "bruce"', 'builtin = "bruce"\nrest_s = 30\nstage_s = 30\nrecovery_s = 60')
        text = text.replace("levels = 13", "levels = 4")
    s = cvsid.study(text=text, threads=a.threads, out=os.path.join(a.out, "age_sex.h5"))
    t = s.table
    ok = t[t["status"] == 0]
    print(f"{len(t)} samples, {len(ok)} ok; outputs: {', '.join(t.attrs['output_names'])}")

    # Peak exercise SBP per age, men and women side by side, and its change per decade.
    peak = ok.pivot_table(index="age", columns="sex", values="peak_sbp_ao_exercise")
    print(peak.round(1).to_string())
    for sex, g in ok.groupby("sex"):
        slope = np.polyfit(g["age"], g["peak_sbp_ao_exercise"], 1)[0]
        print(f"{sex}: peak SBP changes by {10 * slope:+.2f} mmHg per decade; K2 from {g['K2'].max():.3g} "
              f"to {g['K2'].min():.3g} mmHg/ml")
    # Lower K2 (older) means higher exercise pressure: the correlation over all samples.
    print(f"correlation of K2 and peak SBP: {ok['K2'].corr(ok['peak_sbp_ao_exercise']):.3f}")

    for name, fig in plots.study_vs_age(t):
        path = os.path.join(a.out, name)
        fig.savefig(path, dpi=110)
        print(path)


if __name__ == "__main__":
    main()
