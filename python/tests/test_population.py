"""cvsid.fit_population against `cvsid fit --population`: the same settings give the same
/population (every dataset and attribute but the wall times, bit for bit, diagnostics included)
and the same configuration and settings hash (the executable's --resume takes the Python file as
its own), and the returned frames are the readers' of that file."""
import shutil

import numpy as np
import pytest

import cvsid
from conftest import SYNTHETIC, assert_same_group, one_patient_manifest, run_exe

WALL = ("@wall_s", "outer_wall_s")  # measured times, the only values that differ between runs


def four_patients(tmp_path):
    """A manifest of the first four bundled synthetic patients, their files copied beside it."""
    rows = open(f"{SYNTHETIC}/patients.csv").read().splitlines()
    for row in rows[1:5]:
        for name in row.split(",")[3:5]:
            shutil.copyfile(f"{SYNTHETIC}/{name}", tmp_path / name)
    p = tmp_path / "four.csv"
    p.write_text("\n".join(rows[:5]) + "\n")
    return str(p)


def test_fit_population_same_as_executable(tmp_path):
    cohort = four_patients(tmp_path)
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("--threads", "1", "fit", "--population", "--cohort", cohort, "--until", "20", "--random", "K2",
            "--covariates", "K2: age", "--vpc", "2", "--seed", "3", "--out", a)
    pop = cvsid.fit_population(cohort, random=["K2"], covariates="K2: age", until=20, vpc=2, seed=3, threads=1, out=b)
    assert pop.path == b
    assert_same_group(a, b, "/population", skip=WALL)
    assert cvsid.read_root(a)["config"] == cvsid.read_root(b)["config"] == pop.config
    # The executable's --resume finds the Python file (as its own OUT) complete: same settings hash.
    shutil.copyfile(b, a)
    _, err = run_exe("--threads", "1", "fit", "--population", "--cohort", cohort, "--until", "20", "--random", "K2",
                     "--covariates", "K2: age", "--vpc", "2", "--seed", "3", "--out", a, "--resume")
    assert "is complete, nothing to do" in err
    # The frames are the readers' of the file.
    ref = cvsid.read_population(b)
    for key in ("theta", "random", "patients", "readings"):
        assert ref[key].equals(pop.population[key]), key
    assert cvsid.read_population_diagnostics(b)["readings"].equals(pop.diagnostics["readings"])
    assert list(pop.population["patients"]["patient_id"]) == ["P00100", "P00101", "P00102", "P00103"]
    assert np.isfinite(pop.population["theta"]["estimate"]).all()


def test_fit_population_scm_same_as_executable(tmp_path):
    # The stepwise covariate search runs in the job: the keyword scm gives the executable's
    # /population/scm (every tested model, bit for bit) and the same final model around it.
    cohort = four_patients(tmp_path)
    a, b = str(tmp_path / "exe.h5"), str(tmp_path / "py.h5")
    run_exe("--threads", "1", "fit", "--population", "--cohort", cohort, "--until", "20", "--random", "K2",
            "--scm", "K2: age, sex", "--out", a)
    pop = cvsid.fit_population(cohort, random="K2", scm=["K2: age, sex"], until=20, threads=1, out=b)
    assert_same_group(a, b, "/population", skip=WALL)
    assert cvsid.read_root(a)["config"] == cvsid.read_root(b)["config"] == pop.config
    assert 'scm = "K2: age, sex"' in pop.config
    scm = pop.population["scm"]
    assert scm.equals(cvsid.read_population(a)["scm"])
    assert scm.attrs["candidates"] == "K2: age, sex" and scm.attrs["base"] == ""
    assert list(scm["phase"][:3]) == ["base", "forward", "forward"]
    assert list(scm["relation"][1:3]) == ["K2:age", "K2:sex"]
    final = ["K2:intercept"] + ["K2:" + t for t in ("age", "sex") if t in scm.attrs["final_model"]]
    assert list(pop.population["theta"]["name"]) == final


def test_fit_population_without_out_reads_a_temporary_file(tmp_path):
    cohort = four_patients(tmp_path)
    pop = cvsid.fit_population(cohort, random="K2", until=10, threads=1)
    assert pop.path is None
    assert list(pop.population["random"]["param"]) == ["K2"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["four.csv"] + [
        n for r in open(cohort).read().splitlines()[1:] for n in r.split(",")[3:5]])


def test_fit_population_bad_settings_name_the_keyword(tmp_path):
    cohort = four_patients(tmp_path)
    out = str(tmp_path / "p.h5")
    with pytest.raises(cvsid.InputError, match=r"^random K9: unknown parameter K9 for model closed-loop \(known: "):
        cvsid.fit_population(cohort, random="K9", out=out)
    with pytest.raises(cvsid.InputError, match=r"^random: required"):
        cvsid.fit_population(cohort, out=out)
    with pytest.raises(cvsid.InputError, match=r"^omega bogus: must be diagonal, full or block:A,B\[;C,D\]"):
        cvsid.fit_population(cohort, random="K2", omega="bogus", out=out)
    with pytest.raises(cvsid.InputError, match=r"^bounds K2=1:0.1: must be 0 < LOW < HIGH$"):
        cvsid.fit_population(cohort, random="K2", bounds={"K2": (1, 0.1)}, out=out)
    with pytest.raises(cvsid.InputError, match=r"^vpc_bins time:0: must be reading or time:N with N >= 1$"):
        cvsid.fit_population(cohort, random="K2", vpc=2, vpc_bins="time:0", out=out)
    with pytest.raises(cvsid.InputError, match=r"^scm K2: age: not used with candidates \(the search varies"):
        cvsid.fit_population(cohort, random="K2", candidates="K2; K2,k_w", scm="K2: age", out=out)
    with pytest.raises(cvsid.InputError, match=r"^scm K2: age: K2:age is already in covariates \(the base model\)"):
        cvsid.fit_population(cohort, random="K2", covariates="K2: age", scm="K2: age", out=out)
    with pytest.raises(cvsid.InputError, match=r"^vpc_strata height: column 'height' is not in the manifest .*four.csv "
                       r"\(columns to stratify by: sex, site, age\)$"):
        cvsid.fit_population(cohort, random="K2", vpc=2, vpc_strata="height", out=out)
    one = one_patient_manifest(tmp_path)
    with pytest.raises(cvsid.InputError, match=r"^bootstrap 3: cannot start, .*one.csv has 1 patient \(case resampling"):
        cvsid.fit_population(one, random="K2", bootstrap=3, out=out)
    assert not (tmp_path / "p.h5").exists()


def test_keyboard_interrupt_keeps_the_checkpoints_the_executable_resumes(tmp_path):
    # SIGINT during the fit: KeyboardInterrupt after the current outer iteration, whose
    # checkpoint stays in OUT.part; the executable's --resume continues it to the estimates of an
    # uninterrupted call (to the modes' precision: the resumed modes are recomputed from the etas).
    import os
    import signal
    import threading
    cohort = four_patients(tmp_path)
    a, b = str(tmp_path / "resumed.h5"), str(tmp_path / "whole.h5")
    args = dict(random="K2", candidates=["K2", "K2 | k_w"], until=60, threads=1)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt, match=r"cvsid.fit_population interrupted: the fit's checkpoints are in .*resumed.h5.part"):
        cvsid.fit_population(cohort, out=a, **args)
    timer.join()
    assert not os.path.exists(a) and os.path.exists(a + ".part")
    _, err = run_exe("--threads", "1", "fit", "--population", "--cohort", cohort, "--until", "60", "--random", "K2",
                     "--candidates", "K2; K2 | k_w", "--out", a, "--resume")
    assert "continues from outer iteration" in err, err
    whole, resumed = cvsid.fit_population(cohort, out=b, **args).population, cvsid.read_population(a)
    assert np.allclose(resumed["theta"]["estimate"], whole["theta"]["estimate"], rtol=1e-5, atol=1e-6)
    assert resumed["attrs"]["m2ll"] == pytest.approx(whole["attrs"]["m2ll"], abs=1e-4)
    assert list(resumed["selection"]["candidate"]) == ["K2", "K2,k_w"]  # random set = random's: no split shown
