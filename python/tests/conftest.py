"""Shared fixtures of the cvsid Python tests (run by ctest python_pytest with PYTHONPATH=build/python,
CVSID_EXE = the executable built beside the module, CVSID_SOURCE_DIR = the source tree)."""
import os
import subprocess

import h5py
import numpy as np
import pytest

SRC = os.environ.get("CVSID_SOURCE_DIR", os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..")))
EXE = os.environ.get("CVSID_EXE", os.path.join(SRC, "build", "cli", "cvsid"))
SYNTHETIC = os.path.join(SRC, "data", "sets", "synthetic")


def run_exe(*args, check=True):
    """Runs the executable; returns (exit code, stderr)."""
    r = subprocess.run([EXE, *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(f"cvsid {' '.join(args)} failed ({r.returncode}): {r.stderr}")
    return r.returncode, r.stderr


def datasets(path, group):
    """Every dataset under group as {relative name: numpy value} and every attribute of every
    object as {name@attr: value}: the content two files must share to be 'the same file'."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for k, v in obj.attrs.items():
                out[f"{name}@{k}"] = v
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f[group].visititems(visit)
        for k, v in f[group].attrs.items():
            out[f"@{k}"] = v
    return out


def assert_same_group(a, b, group, skip=()):
    da, db = datasets(a, group), datasets(b, group)
    assert sorted(k for k in da if k not in skip) == sorted(k for k in db if k not in skip)
    for k in da:
        if k in skip:
            continue
        x, y = np.asarray(da[k]), np.asarray(db[k])
        if x.dtype.kind == "f":
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), k
        else:
            assert x.shape == y.shape and (x == y).all(), k


def one_patient_manifest(tmp_path, patient="P00100"):
    """A manifest of one bundled synthetic patient, its files copied beside it (`cvsid fit` reads
    only files inside the manifest's folder unless --allow-outside-files is given)."""
    import shutil
    for name in (f"{patient}_inputs.csv", f"{patient}_beat.csv"):
        shutil.copyfile(f"{SYNTHETIC}/{name}", tmp_path / name)
    p = tmp_path / "one.csv"
    p.write_text("patient_id,age,sex,inputs,measurements,site\n"
                 f"{patient},48,M,{patient}_inputs.csv,{patient}_beat.csv,ao\n")
    return str(p)


@pytest.fixture
def manifest(tmp_path):
    return one_patient_manifest(tmp_path)
