"""cvsid.study against `cvsid study` on a small Sobol study of model D at rest (16 samples of
30 s), and the /study, /simulation, /batch and /tune readers against the files' datasets."""
import h5py
import numpy as np
import pandas as pd
import pytest

import cvsid
from conftest import SRC, assert_same_group, run_exe

CONFIG = """model = "closed-loop"
seed = 3
[protocol]
builtin = "rest"
duration_s = 30
[parameters]
T2 = [5, 15]
[covariates]
age = { min = 30, max = 60 }
sex = "M"
[design]
type = "sobol"
N = 4
bootstrap = 50
[[outputs]]
kind = "max"
observable = "p_ao"
window = "all"
[[outputs]]
kind = "sbp"
at_s = 20
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    cfg = tmp / "small.toml"
    cfg.write_text(CONFIG)
    exe, py = str(tmp / "exe.h5"), str(tmp / "py.h5")
    run_exe("--threads", "2", "study", "--config", str(cfg), "--out", exe)
    s = cvsid.study(str(cfg), out=py, threads=2)
    return {"cfg": str(cfg), "exe": exe, "py": py, "result": s}


def test_study_same_as_executable(study):
    assert_same_group(study["exe"], study["py"], "/study")
    with h5py.File(study["exe"], "r") as f:
        assert f.attrs["config"] == cvsid.read_root(study["py"])["config"]
        assert np.array_equal(study["result"].table[["T2", "age"]].to_numpy(), f["study/samples"][()])


def test_study_from_text_equals_from_file(study):
    s = cvsid.study(text=CONFIG, threads=1, batch=5)  # another thread count and batch size: same rows
    pd.testing.assert_frame_equal(s.table, study["result"].table)
    pd.testing.assert_frame_equal(s.indices, study["result"].indices)


def test_study_reader_round_trip(study):
    t, r = cvsid.read_study(study["exe"]), study["result"]
    pd.testing.assert_frame_equal(t, r.table, check_like=False)
    assert t.attrs["design"] == "sobol" and t.attrs["model"] == "closed-loop"
    assert list(t.columns[:4]) == ["sample", "status", "T2", "age"]
    assert {"p_ao_max", "sex", "K2"} <= set(t.columns)
    idx = cvsid.read_study_indices(study["exe"])
    pd.testing.assert_frame_equal(idx, r.indices)
    with h5py.File(study["exe"], "r") as f:
        assert np.array_equal(idx["ST"].to_numpy(), f["study/sobol/ST"][()].reshape(-1), equal_nan=True)
        assert np.array_equal(t["K2"].to_numpy(), f["study/covariates/K2"][()])


def test_study_bad_config(tmp_path):
    with pytest.raises(cvsid.InputError, match=r"^text.*design"):
        cvsid.study(text=CONFIG.replace('type = "sobol"', 'type = "nope"'))
    with pytest.raises(cvsid.InputError, match="exactly one of config"):
        cvsid.study()


def test_simulation_reader_round_trip_and_lazy_window(tmp_path):
    path = str(tmp_path / "sim.h5")
    s = cvsid.simulate("open-loop", beats=4, record_beats=0, out=path)
    full = cvsid.read_simulation(path, states=True)
    assert np.array_equal(full.index.to_numpy(), s.time_s)
    for n, v in s.observables.items():
        assert np.array_equal(full[n].to_numpy(), v), n
    assert np.array_equal(full[[f"state_{n}" for n in s.state_names]].to_numpy(), s.states)
    part = cvsid.read_simulation(path, columns=["p_ao", "q_av"], t0=1.0, t1=2.0)
    assert list(part.columns) == ["p_ao", "q_av"]
    pd.testing.assert_frame_equal(part, full.loc[1.0:2.0, ["p_ao", "q_av"]])
    rd = cvsid.read_simulation_readings(path)
    pd.testing.assert_frame_equal(rd, s.beat_readings[rd.columns])
    assert full.attrs["model"] == "open-loop" and full.attrs["beats"] == 4
    with pytest.raises(cvsid.SchemaError, match="no /fit group"):
        cvsid.read_fit(path)
    with pytest.raises(cvsid.SchemaError, match="has no nope"):
        cvsid.read_simulation(path, columns=["nope"])


def test_batch_reader_round_trip(tmp_path):
    path = str(tmp_path / "batch.h5")
    b = cvsid.simulate_batch("open-loop", {"R_Sar": [1.0e8, 1.3e8, 1.6e8]}, beats=3, out=path)
    pd.testing.assert_frame_equal(cvsid.read_batch(path), b.table)
    two = cvsid.read_batch_readings(path, instances=["3", "1"])
    assert list(two["instance_id"].unique()) == ["1", "3"]
    assert np.array_equal(two[two["instance_id"] == "3"]["map_sa"].to_numpy(), b.readings_arrays["map_sa"][2])


TUNE = """[reference]
file = "{src}/data/sets/thesis/tmt.csv"
[simulation]
sample_every_s = 5.0
[grid]
alpha = [5, 10, 20]
"""


def test_tune_reader_round_trip(tmp_path):
    cfg = tmp_path / "tune.toml"
    cfg.write_text(TUNE.format(src=SRC))
    path = str(tmp_path / "tune.h5")
    run_exe("tune", "--config", str(cfg), "--out", path)
    t = cvsid.read_tune(path)
    with h5py.File(path, "r") as f:
        names = [s.decode() for s in f["tune/metric_names"][()]]
        assert np.array_equal(t[names].to_numpy(), f["tune/metrics"][()], equal_nan=True)
        assert np.array_equal(t["alpha"].to_numpy(), f["tune/grid"][()][:, 0])
        assert np.array_equal(t["stable"].to_numpy(), f["tune/stable"][()])
    assert list(t["alpha"]) == [5.0, 10.0, 20.0]
    assert cvsid.read_tune_optimum(path) is None  # no [optimize] table


INTERRUPTED = """model = "closed-loop"
seed = 5
[protocol]
builtin = "rest"
duration_s = 120
[parameters]
K2 = [0.2, 0.8]
[design]
type = "lhs"
N = 32
[[outputs]]
kind = "mean"
observable = "p_ao"
window = "all"
"""


def test_keyboard_interrupt_keeps_committed_rows_and_the_executable_resumes(tmp_path):
    # batch=1: the smallest batch, one pack of the lanes kernel (studies/study.hpp sample_unit; 4 on this
    # 32-sample study with 8 lanes, each a few tenths of a second). SIGINT after 0.3 s stops the
    # study between two batches with the rows so far committed in OUT.part; `cvsid study --resume` completes that file, and the result is
    # the uninterrupted study's.
    import os
    import signal
    import threading
    cfg = tmp_path / "s.toml"
    cfg.write_text(INTERRUPTED)
    out = tmp_path / "s.h5"
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt, match=r"cvsid.study interrupted: \d+ of 32 samples computed and committed"):
        cvsid.study(str(cfg), out=str(out), threads=1, batch=1)
    timer.join()
    part = tmp_path / "s.h5.part"
    assert not out.exists() and part.exists()
    status = cvsid.read_study(str(part))["status"]
    assert (status == 0).sum() >= 1 and (status == -1).sum() >= 1
    run_exe("study", "--config", str(cfg), "--out", str(out), "--resume")
    whole = cvsid.study(str(cfg), threads=2)
    pd.testing.assert_frame_equal(cvsid.read_study(str(out)), whole.table, check_like=False, check_exact=True,
                                  obj="resumed study")
