"""cvsid.fit: the first 60 s of one bundled synthetic patient (data/sets/synthetic, known truth),
fitted from the manifest, from in-memory arrays and by the executable: the same numbers."""
import numpy as np
import pandas as pd
import pytest

import cvsid
from conftest import assert_same_group, run_exe

FREE = ["K2", "T1", "T2"]


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    from conftest import one_patient_manifest
    tmp = tmp_path_factory.mktemp("fit")
    manifest = one_patient_manifest(tmp)
    exe_out, py_out = str(tmp / "exe.h5"), str(tmp / "py.h5")
    run_exe("fit", "--cohort", manifest, "--model", "closed-loop", "--free", ",".join(FREE), "--until", "60",
            "--out", exe_out)
    from_manifest = cvsid.fit(manifest, free=FREE, until=60, out=py_out)
    from_memory = cvsid.fit(patients=cvsid.load_cohort(manifest), free=FREE, until=60)
    return {"manifest": manifest, "exe": exe_out, "py": py_out, "from_manifest": from_manifest,
            "from_memory": from_memory}


NUMBERS = ["status", "cost", "rmse_mmHg", "iterations", "n_simulations"] + \
          [f"{p}{s}" for p in FREE for s in ("", "_se", "_lo", "_hi", "_identifiable")]


def test_in_memory_fit_equals_manifest_fit(fits):
    a, b = fits["from_manifest"], fits["from_memory"]
    pd.testing.assert_frame_equal(a.table[NUMBERS], b.table[NUMBERS])
    pd.testing.assert_frame_equal(a.traces, b.traces)
    pd.testing.assert_frame_equal(a.starts, b.starts)
    assert np.array_equal(a.covariance, b.covariance, equal_nan=True)


def test_fit_equals_the_executables_file(fits):
    exe = cvsid.read_fit(fits["exe"])
    mine = fits["from_manifest"].table
    pd.testing.assert_frame_equal(exe[NUMBERS + ["patient_id", "age", "sex"]], mine[NUMBERS + ["patient_id", "age", "sex"]])
    pd.testing.assert_frame_equal(cvsid.read_fit_traces(fits["exe"]), fits["from_manifest"].traces)
    # The file written from Python holds the same /fit, up to the wall time, with the same data
    # and settings hashes, and the same resolved configuration: the executable continues it.
    assert_same_group(fits["exe"], fits["py"], "/fit", skip={"wall_s"})
    assert cvsid.read_root(fits["exe"])["config"] == cvsid.read_root(fits["py"])["config"]


def test_executable_resume_accepts_a_complete_python_file(fits):
    code, err = run_exe("fit", "--cohort", fits["manifest"], "--model", "closed-loop", "--free", ",".join(FREE),
                        "--until", "60", "--out", fits["py"], "--resume")
    assert code == 0 and "is complete, nothing to do" in err, err
    # Other settings are refused, naming the difference.
    code, err = run_exe("fit", "--cohort", fits["manifest"], "--model", "closed-loop", "--free", ",".join(FREE),
                        "--until", "50", "--out", fits["py"], "--resume", check=False)
    assert code == 2 and "settings differ from the file's: until (file: 60, now: 50)" in err, err


def test_fit_result_is_sane(fits):
    t = fits["from_manifest"].table
    assert list(t["patient_id"]) == ["P00100"] and t.loc[0, "status"] in (0, 1)
    # 60 s at rest determine K2 (README "Fit a cohort"): its interval holds the estimate.
    assert t.loc[0, "K2_lo"] < t.loc[0, "K2"] < t.loc[0, "K2_hi"]
    assert t.loc[0, "rmse_mmHg"] < 10


def test_fit_reader_round_trip(fits):
    py = fits["py"]
    mine = fits["from_manifest"]
    pd.testing.assert_frame_equal(cvsid.read_fit(py)[NUMBERS + ["wall_s", "message"]], mine.table[NUMBERS + ["wall_s", "message"]])
    pd.testing.assert_frame_equal(cvsid.read_fit_traces(py), mine.traces)
    pd.testing.assert_frame_equal(cvsid.read_fit_starts(py), mine.starts)
    pd.testing.assert_frame_equal(cvsid.read_fit_correlation(py), mine.correlation)
    assert cvsid.read_fit(py).attrs["model"] == "closed-loop"


def test_fit_bad_arguments(fits, tmp_path):
    with pytest.raises(cvsid.InputError, match=r"^free K2,nope: unknown parameter\(s\) nope for model closed-loop"):
        cvsid.fit(fits["manifest"], free=["K2", "nope"])
    with pytest.raises(cvsid.InputError, match="exactly one of cohort"):
        cvsid.fit(free=["K2"])
    with pytest.raises(cvsid.InputError, match=r"^bounds T1: not a free parameter"):
        cvsid.fit(fits["manifest"], free=["K2"], bounds={"T1": (1, 2)})
    p = cvsid.load_cohort(fits["manifest"])[0]
    p["measurements"] = p["measurements"].assign(time_s=p["measurements"]["time_s"] + 1e4)
    with pytest.raises(cvsid.InputError, match=r"^patient P00100: measurements: reading at time_s=.* is before|after"):
        cvsid.fit(patients=[p], free=["K2"], until=60)
    # The executable refuses the same unknown name with the same rule text.
    code, err = run_exe("fit", "--cohort", fits["manifest"], "--model", "closed-loop", "--free", "K2,nope",
                        "--out", str(tmp_path / "x.h5"), check=False)
    assert code == 2 and "--free K2,nope: unknown parameter(s) nope for model closed-loop" in err


def test_keyboard_interrupt_stops_handing_out_patients(tmp_path):
    # Six patients fitted one after the other; SIGINT during the first: the call returns with
    # KeyboardInterrupt once the patient in flight is done, without fitting the others, and the
    # committed patients stay in OUT.part.
    import os
    import signal
    import threading
    from conftest import SYNTHETIC
    out = tmp_path / "fits.h5"
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt, match=r"cvsid.fit interrupted: [1-5] of 6 patients fitted"):
        cvsid.fit(f"{SYNTHETIC}/patients.csv", free=FREE, until=60, threads=1, out=str(out))
    timer.join()
    assert not out.exists() and (tmp_path / "fits.h5.part").exists()
    part = cvsid.read_fit(str(tmp_path / "fits.h5.part"))
    assert (part["status"] >= 0).sum() in range(1, 6) and (part["status"] == -1).sum() >= 1
    # The executable continues the file written from Python (same settings, manifest and data
    # hashes): it fits only the rest and keeps the committed rows as they are.
    code, err = run_exe("fit", "--cohort", f"{SYNTHETIC}/patients.csv", "--model", "closed-loop", "--free",
                        ",".join(FREE), "--until", "60", "--out", str(out), "--resume")
    assert code == 0 and f"resuming: {(part['status'] >= 0).sum()} done" in err, err
    full = cvsid.read_fit(str(out))
    assert (full["status"] >= 0).all() and not (tmp_path / "fits.h5.part").exists()
    done = part["status"] >= 0
    pd.testing.assert_frame_equal(full.loc[done, NUMBERS + ["wall_s"]], part.loc[done, NUMBERS + ["wall_s"]])
    # The rows the executable added are those an uninterrupted Python fit gives.
    rest = [p for p, d in zip(cvsid.load_cohort(f"{SYNTHETIC}/patients.csv"), done) if not d][:1]
    again = cvsid.fit(patients=rest, free=FREE, until=60).table
    pd.testing.assert_frame_equal(full.loc[full["patient_id"] == rest[0]["patient_id"], NUMBERS].reset_index(drop=True),
                                  again[NUMBERS])
