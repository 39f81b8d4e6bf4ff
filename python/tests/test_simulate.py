"""cvsid.simulate and cvsid.simulate_batch against the executable: the same settings give the
same /simulation and /batch (every dataset and attribute bit for bit; the root attribute
config too), and the returned arrays are the file's."""
import os
import signal
import threading
import time

import h5py
import numpy as np
import pandas as pd
import pytest

import cvsid
from conftest import SYNTHETIC, assert_same_group, run_exe


def test_open_loop_same_as_executable(tmp_path):
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "open-loop", "--beats", "6", "--set", "R_Sar=1.5e8", "--out", a)
    s = cvsid.simulate("open-loop", {"R_Sar": 1.5e8}, beats=6, out=b)
    assert_same_group(a, b, "/simulation")
    with h5py.File(a, "r") as f:
        assert f.attrs["config"] == cvsid.read_root(b)["config"]
        assert np.array_equal(s.time_s, f["simulation/time_s"][()])
        assert np.array_equal(s.states, f["simulation/states"][()])
        assert np.array_equal(s.observables["p_ao"], f["simulation/observables/p_ao"][()])
        assert np.array_equal(s.readings["sbp_ao"], f["simulation/observables/sbp_ao"][()])
    assert s.ok and s.beats == 6 and list(s.trajectory.columns) == list(s.observables)


def test_open_loop_until_steady_same_as_executable(tmp_path):
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "open-loop", "--valves", "pressure", "--until-steady", "1e-2", "--out", a)
    s = cvsid.simulate("open-loop", valves="pressure", until_steady=1e-2, out=b)
    assert s.steady
    assert_same_group(a, b, "/simulation")


def test_closed_loop_inputs_frame_same_as_executable_file(tmp_path):
    # The patient's inputs file given to the executable, and the same table as a DataFrame.
    inputs = os.path.join(SYNTHETIC, "P00100_inputs.csv")
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "closed-loop", "--inputs", inputs, "--duration", "30", "--set", "K2=0.4",
            "--out", a)
    s = cvsid.simulate("closed-loop", {"K2": 0.4}, inputs=pd.read_csv(inputs, comment="#"), duration=30, out=b)
    assert_same_group(a, b, "/simulation")
    with h5py.File(a, "r") as f:
        # One configuration text for both, naming the run's sampling (closed-loop: 0.01 s by default).
        assert f.attrs["config"] == cvsid.read_root(b)["config"]
        assert "\nsample_every = 0.01\n" in f.attrs["config"]
        assert np.array_equal(s.reading_time_s, f["simulation/reading_time_s"][()])
        assert np.array_equal(s.readings["dbp_sa"], f["simulation/observables/dbp_sa"][()])


def test_closed_loop_protocol_batch_integrator_same_as_executable(tmp_path):
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "closed-loop", "--protocol", "rest", "--duration", "20", "--integrator", "batch",
            "--reading-every", "2", "--out", a)
    s = cvsid.simulate("closed-loop", protocol="rest", duration=20, integrator="batch", reading_every=2, out=b)
    assert_same_group(a, b, "/simulation")
    assert np.array_equal(s.reading_time_s, np.arange(1, 11) * 2.0)


def test_parameter_set_same_as_executable_and_beat_flows(tmp_path):
    # --parameter-set and parameter_set= give the same file, sv/co/svr included; the set's values
    # are docs/model.md's legacy-exercise row, and params apply on top of them.
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "closed-loop", "--protocol", "bruce", "--duration", "150", "--integrator", "batch",
            "--parameter-set", "legacy-exercise", "--set", "K2=0.4", "--out", a)
    s = cvsid.simulate("closed-loop", protocol="bruce", duration=150, integrator="batch",
                       parameter_set="legacy-exercise", params={"K2": 0.4}, out=b)
    assert_same_group(a, b, "/simulation")
    legacy = cvsid.parameter_set("closed-loop", "legacy-exercise")
    assert {k: legacy[k] for k in ("k_w", "g_w", "k_v", "k_e", "k_mp")} == {"k_w": 0.3, "g_w": 0.5, "k_v": 1.0,
                                                                           "k_e": 0.0, "k_mp": 0.0}
    r = s.beat_readings
    assert {"sv", "co", "svr"} <= set(r.columns)
    # co = sv HR / 60 (l/min) with HR 80 at rest
    rest = r[r.reading_time_s <= 120]
    assert np.allclose(rest.co, rest.sv * 80 / 60 / 1000 * 60, rtol=1e-9)
    assert sorted(cvsid.read_simulation_readings(b).columns) == sorted(r.columns)
    with pytest.raises(cvsid.InputError, match=r"parameter_set nope: unknown parameter set for model closed-loop"):
        cvsid.simulate("closed-loop", protocol="rest", duration=2, parameter_set="nope")


def test_batch_same_as_executable(tmp_path):
    table = pd.DataFrame({"instance_id": ["a", "b", "c"], "R_Sar": [1.0e8, 1.267e8, 1.6e8], "K_Sao": [4e8, 4.44e8, 5e8]})
    csv = tmp_path / "batch.csv"
    table.to_csv(csv, index=False)
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("--threads", "2", "simulate", "--model", "open-loop", "--batch", str(csv), "--beats", "8", "--out", a)
    r = cvsid.simulate_batch("open-loop", table, beats=8, threads=2, out=b)
    assert_same_group(a, b, "/batch")
    # One configuration text for both (the rows' source aside: a file there, arrays here).
    assert cvsid.read_root(a)["config"].replace(f'batch = "{csv}"', 'batch = "(in memory)"') == cvsid.read_root(b)["config"]
    assert list(r.table["instance_id"]) == ["a", "b", "c"] and (r.table["status"] == 0).all()
    assert r.readings_arrays["sbp_ao"].shape == (3, 8)
    # the readings frame is the file's, one row per (instance, reading)
    pd.testing.assert_frame_equal(r.readings, cvsid.read_batch_readings(b))


@pytest.mark.parametrize("integrator", [None, "cvodes"])
def test_batch_closed_loop_same_as_executable(tmp_path, integrator):
    # None: both sides' default for model D (the lanes kernel, attribute integrator = "lanes").
    table = pd.DataFrame({"K2": [0.3, 0.5]})
    csv = tmp_path / "batch.csv"
    table.to_csv(csv, index=False)
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    choice = ["--integrator", integrator] if integrator else []
    run_exe("simulate", "--model", "closed-loop", "--protocol", "rest", "--duration", "20", "--batch", str(csv),
            *choice, "--out", a)
    cvsid.simulate_batch("closed-loop", table, protocol="rest", duration=20, integrator=integrator, out=b)
    assert_same_group(a, b, "/batch")
    with h5py.File(b, "r") as f:
        name = f["batch"].attrs["integrator"]
        assert (name.decode() if isinstance(name, bytes) else name) == (integrator or "lanes")


def exe_message(*args):
    code, err = run_exe(*args, check=False)
    assert code == 2
    assert err.startswith("cvsid: error: ")
    return err[len("cvsid: error: "):].strip()


def test_bad_parameter_raises_the_engines_message(tmp_path):
    # The rule text is the engine's; only the option's name differs (--set on the command line).
    with pytest.raises(cvsid.InputError) as e:
        cvsid.simulate("open-loop", {"R_Sar": -1.0})
    exe = exe_message("simulate", "--model", "open-loop", "--set", "R_Sar=-1", "--out", str(tmp_path / "x.h5"))
    assert str(e.value) == "params: R_Sar=-1 must be > 0 (systemic arterial resistance)"
    assert exe == str(e.value).replace("params", "--set", 1)
    with pytest.raises(ValueError, match=r"^params nope=1: unknown parameter 'nope' for model open-loop \(known: K_Sao,"):
        cvsid.simulate("open-loop", {"nope": 1})


def test_bad_inputs_raise_with_row_and_rule():
    bad = pd.DataFrame({"time_s": [0.0, 10.0, 20.0], "hr_bpm": [70.0, 300.0, 70.0], "workload": [0.0, 0.0, 0.0]})
    with pytest.raises(cvsid.InputError, match=r"^inputs:3: .*hr_bpm"):
        cvsid.simulate("closed-loop", inputs=bad)
    with pytest.raises(cvsid.InputError, match="exactly one of inputs"):
        cvsid.simulate("closed-loop")
    with pytest.raises(cvsid.InputError, match="^beats: does not apply to model closed-loop$"):
        cvsid.simulate("closed-loop", protocol="rest", beats=3)
    with pytest.raises(cvsid.InputError, match=r"^duration=-1: must be > 0 s and finite$"):
        cvsid.simulate("open-loop", duration=-1)
    with pytest.raises(cvsid.InputError, match="^params_table row 1 \\(2\\): K2=-0.5 must be >= 0"):
        cvsid.simulate_batch("closed-loop", pd.DataFrame({"K2": [0.4, -0.5]}), protocol="rest")


def test_output_rules_of_the_executable(tmp_path):
    # results::Output: a file that is not a results file of this kind is not replaced without force.
    other = tmp_path / "notes.h5"
    other.write_text("mine\n")
    with pytest.raises(cvsid.InputError, match="notes.h5"):
        cvsid.simulate("open-loop", beats=2, out=str(other))
    assert other.read_text() == "mine\n"


def test_params_table():
    t = cvsid.params("closed-loop")
    assert {"K2", "T1", "T2"} <= set(t.index)
    assert list(t.columns) == ["unit", "default", "rule", "fit_lower", "fit_upper", "description"]
    k2 = t.loc["K2"]
    assert k2["fit_lower"] == pytest.approx(k2["default"] / 10) and k2["fit_upper"] == pytest.approx(k2["default"] * 10)
    with pytest.raises(cvsid.InputError, match="unknown model"):
        cvsid.params("model-z")


def test_keyboard_interrupt_stops_a_batch_and_writes_nothing(tmp_path):
    # 32 full Bruce tests: far longer than the 0.5 s after which SIGINT arrives. The call must
    # end with KeyboardInterrupt (not finish the batch), leave no file, and restore Python's handler.
    out = tmp_path / "never.h5"
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt, match="simulate_batch interrupted"):
        cvsid.simulate_batch("closed-loop", pd.DataFrame({"K2": np.linspace(0.3, 0.6, 32)}), protocol="bruce",
                             integrator="cvodes", out=str(out))
    timer.join()
    assert not out.exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def square_reference(t_end):
    """Model C's reference stepping between 93 and 110 mmHg every 5 s up to t_end."""
    t = np.arange(0.0, t_end, 5.0)
    return {"time_s": t, "p_ref_mmHg": np.where(np.arange(t.size) % 2 == 0, 93.0, 110.0)}


# One long run per integrator and driver: each takes several seconds uninterrupted (measured on
# the 2-core test machine: 4 to 30 s; model D over the whole Bruce protocol, model A for 20000
# beats, model C over hours of a stepping reference), so a return within the bound after
# SIGINT means the run stopped, not finished.
LONG_RUNS = [
    ("cvodes", lambda out: cvsid.simulate("closed-loop", protocol="bruce", integrator="cvodes", out=out)),
    ("batch", lambda out: cvsid.simulate("closed-loop", protocol="bruce", integrator="batch", out=out)),
    ("lanes", lambda out: cvsid.simulate("closed-loop", protocol="bruce", integrator="lanes", out=out)),
    ("open-loop", lambda out: cvsid.simulate("open-loop", beats=20000, record_beats=1, out=out)),
    ("controller", lambda out: cvsid.simulate("controller", inputs=square_reference(40000.0), sample_every=60,
                                              out=out)),
    ("controller-batch", lambda out: cvsid.simulate("controller", inputs=square_reference(200000.0), sample_every=60,
                                                    integrator="batch", out=out)),
]


@pytest.mark.parametrize("name,run", LONG_RUNS, ids=[n for n, _ in LONG_RUNS])
def test_keyboard_interrupt_stops_a_single_simulate(tmp_path, name, run):
    before = cvsid.simulate("closed-loop", protocol="rest", duration=20)
    out = tmp_path / "never.h5"
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt, match="cvsid.simulate interrupted"):
        run(str(out))
    elapsed = time.monotonic() - t0
    timer.join()
    # Stopped within a step of the signal (steps take micro- to milliseconds); 1.5 s leaves room
    # for a loaded machine and is far below the uninterrupted run.
    assert elapsed < 1.5, f"{name}: KeyboardInterrupt only after {elapsed:.2f} s"
    assert not out.exists() and not (tmp_path / "never.h5.part").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # The module still works after the interruption, with the numbers of before it.
    after = cvsid.simulate("closed-loop", protocol="rest", duration=20)
    assert after.ok and np.array_equal(after.readings["sbp_ao"], before.readings["sbp_ao"])
    assert np.array_equal(after.states, before.states)


def test_gil_released_during_a_run():
    # A Python thread keeps running while the engine integrates in another thread.
    ticks = []
    done = threading.Event()

    def engine():
        cvsid.simulate_batch("closed-loop", pd.DataFrame({"K2": [0.3, 0.4, 0.5, 0.6]}), protocol="rest",
                             duration=120, integrator="cvodes")
        done.set()

    t = threading.Thread(target=engine)
    t.start()
    while not done.is_set():
        ticks.append(1)
        done.wait(0.001)
    t.join()
    # With the GIL held the loop could not run at all between the start and the end of the call.
    assert len(ticks) > 20


def test_controller_same_as_executable(tmp_path):
    # Model C over a reference P_ref(t): the executable reads it from a file, Python from a frame.
    ref = pd.DataFrame({"time_s": [0.0, 60.0, 120.0, 300.0], "p_ref_mmHg": [93.0, 110.0, 105.0, 95.0]})
    csv = tmp_path / "ref.csv"
    ref.to_csv(csv, index=False)
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("simulate", "--model", "controller", "--inputs", str(csv), "--set", "alpha=12", "--sample-every", "0.5",
            "--out", a)
    s = cvsid.simulate("controller", {"alpha": 12}, inputs=ref, sample_every=0.5, out=b)
    # Only the name of the inputs differs: the file's path, or "(in memory)".
    assert_same_group(a, b, "/simulation", skip={"@inputs"})
    assert s.ok and s.time_s[0] == 0.0 and s.time_s[-1] == 300.0
    with pytest.raises(cvsid.InputError, match="needs inputs with time_s, p_ref_mmHg"):
        cvsid.simulate("controller")
