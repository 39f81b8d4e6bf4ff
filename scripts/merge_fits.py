#!/usr/bin/python3
"""Join the /fit groups of several `cvsid fit` result files into one (docs/schema.md).

A cohort fit run in pieces (parts of a manifest, on several machines, or resumed over days)
gives one file per piece; this writes one file whose /fit holds every patient, in the order
the files are given, so that `scripts/plot.py` and any reader see one cohort.

Usage:
    /usr/bin/python3 scripts/merge_fits.py OUT.h5 PART1.h5 PART2.h5 ...

Rules (exit 2 with a one-line message naming the file and the rule otherwise):
  - every part is a cvsid results file (root attribute schema = "cvsid-results") with /fit;
  - all parts have the same /fit/param_names and the same /fit attributes model and site;
  - patient ids are unique across the parts;
  - per-patient datasets (first dimension N) are concatenated; /fit/traces/<id> groups and
    /fit/profiles/<param> datasets are copied (profiles must be in all parts or in none).
The root attributes are those of the first part; command_line lists the merge, and config
appends the parts' names. Prints the number of patients written.
"""
import sys

try:
    import h5py
    import numpy as np
except ImportError:  # pragma: no cover - environment problem
    sys.stderr.write("merge_fits.py: h5py/numpy not importable; run with /usr/bin/python3\n")
    sys.exit(2)

SCHEMA = "cvsid-results"


def fail(msg):
    sys.stderr.write(f"merge_fits.py: {msg}\n")
    sys.exit(2)


def strs(ds):
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def open_part(path):
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        fail(f"{path}: cannot open as HDF5 ({e})")
    if f.attrs.get("schema") != SCHEMA:
        fail(f"{path}: not a cvsid results file (root attribute schema != \"{SCHEMA}\")")
    if "fit" not in f:
        fail(f"{path}: has no /fit group")
    return f


def main(argv):
    if len(argv) < 3:
        fail("usage: merge_fits.py OUT.h5 PART1.h5 [PART2.h5 ...]")
    out_path, parts = argv[1], argv[2:]
    if out_path in parts:
        fail(f"{out_path}: the output must not be one of the parts")
    files = [open_part(p) for p in parts]
    first = files[0]["fit"]
    names = strs(first["param_names"])
    per_patient = [k for k, v in first.items() if isinstance(v, h5py.Dataset) and k != "param_names"]
    has_profiles = "profiles" in first
    ids = []
    for path, f in zip(parts, files):
        g = f["fit"]
        if strs(g["param_names"]) != names:
            fail(f"{path}: /fit/param_names {strs(g['param_names'])} differ from {names} ({parts[0]})")
        for a in ("model", "site"):
            if g.attrs.get(a) != first.attrs.get(a):
                fail(f"{path}: /fit attribute {a}={g.attrs.get(a)!r} differs from {first.attrs.get(a)!r} ({parts[0]})")
        if ("profiles" in g) != has_profiles:
            fail(f"{path}: /fit/profiles present in some parts only")
        missing = [k for k in per_patient if k not in g]
        if missing:
            fail(f"{path}: /fit lacks {','.join(missing)}")
        for pid in strs(g["patient_id"]):
            if pid in ids:
                fail(f"{path}: patient_id {pid} already in an earlier part")
            ids.append(pid)

    str_type = h5py.string_dtype("utf-8")
    with h5py.File(out_path, "w") as out:
        for k, v in files[0].attrs.items():
            out.attrs[k] = v
        out.attrs["command_line"] = " ".join(["merge_fits.py"] + argv[1:])
        out.attrs["config"] = str(files[0].attrs.get("config", "")) + "\n[merged]\nparts = " + repr(parts) + "\n"
        g = out.create_group("fit")
        for k, v in first.attrs.items():
            g.attrs[k] = v
        g.create_dataset("param_names", data=np.array(names, dtype=object), dtype=str_type)
        for k in per_patient:
            pieces = [f["fit"][k][()] for f in files]
            if first[k].dtype.kind in "OSU":
                data = [s.decode() if isinstance(s, bytes) else str(s) for p in pieces for s in p]
                g.create_dataset(k, data=np.array(data, dtype=object), dtype=str_type)
            else:
                g.create_dataset(k, data=np.concatenate(pieces, axis=0))
        tr = g.create_group("traces")
        for f in files:
            if "traces" in f["fit"]:
                for pid in f["fit"]["traces"]:
                    f.copy(f["fit"]["traces"][pid], tr, name=pid)
        if has_profiles:
            pg = g.create_group("profiles")
            for pname in first["profiles"]:
                sub = pg.create_group(pname)
                for k in ("value", "chi2"):
                    sub.create_dataset(k, data=np.concatenate([f["fit"]["profiles"][pname][k][()] for f in files], axis=0))
                sub.create_dataset("threshold", data=first["profiles"][pname]["threshold"][()])
    print(f"{len(ids)} patients from {len(parts)} files -> {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
