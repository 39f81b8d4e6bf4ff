#!/usr/bin/python3
"""A seeded random subset of a cohort manifest, for population fits too costly on the whole
cohort (README "Fit a cohort"): N rows drawn without replacement by Python's random.sample with
the given seed, written in the manifest's order beside it (file paths stay relative to it).

    /usr/bin/python3 bench/uci_subset.py uci/patients.csv 20 28     # -> uci/patients_20_seed28.csv
"""
import csv
import os
import random
import sys


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    manifest, n, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    with open(manifest, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    if not 0 < n <= len(body):
        sys.exit("%s: N=%d: must be 1-%d (the manifest's rows)" % (manifest, n, len(body)))
    random.seed(seed)
    picked = sorted(random.sample(range(len(body)), n))
    out = os.path.join(os.path.dirname(manifest), "patients_%d_seed%d.csv" % (n, seed))
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for i in picked:
            w.writerow(body[i])
    print(out)


if __name__ == "__main__":
    main()
