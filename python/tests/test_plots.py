"""cvsid.plots draws from the readers' frames and from the results of cvsid.fit / cvsid.study
alike; `cvsid plot` draws through the package (scripts/plot.py runs cvsid.plot_command)."""
import math
import os
import subprocess

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import cvsid  # noqa: E402
from cvsid import plots  # noqa: E402
from conftest import SYNTHETIC, run_exe  # noqa: E402


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    from conftest import one_patient_manifest
    tmp = tmp_path_factory.mktemp("plots")
    out = str(tmp / "fit.h5")
    f = cvsid.fit(one_patient_manifest(tmp), free=["K2", "T2"], until=30, multistart=2, out=out)
    return f, out, tmp


def names(figures):
    for _, fig in figures:
        plt.close(fig)
    return [n for n, _ in figures]


def test_fit_figures_from_results_and_from_the_file_are_the_same_set(fitted):
    f, path, _ = fitted
    from_result = (names(plots.fit_traces(f.traces, f.table)) + names(plots.fit_estimates(f.table))
                   + names(plots.fit_vs_age(f.table)) + names(plots.fit_starts(f.starts))
                   + names(plots.fit_correlation(f.correlation)))
    table = cvsid.read_fit(path)
    from_file = (names(plots.fit_traces(cvsid.read_fit_traces(path), table)) + names(plots.fit_estimates(table))
                 + names(plots.fit_vs_age(table)) + names(plots.fit_starts(cvsid.read_fit_starts(path)))
                 + names(plots.fit_correlation(cvsid.read_fit_correlation(path))))
    assert from_result == from_file == ["fit_traces_1.png", "fit_estimates.png", "fit_K2_vs_age.png",
                                        "fit_T2_vs_age.png", "fit_starts_1.png", "fit_correlation_1.png"]


def test_fit_traces_panel_holds_the_data(fitted):
    f, _, _ = fitted
    [(name, fig)] = plots.fit_traces(f.traces, f.table)
    ax = fig.axes[0]
    assert ax.get_title().startswith("P00100, 48 y, M")
    sbp = [line for line in ax.get_lines() if line.get_label() == "SBP data"][0]
    assert list(sbp.get_xdata()) == list(f.traces["time_s"])
    plt.close(fig)


def test_trajectories_behind_readings():
    s = cvsid.simulate("closed-loop", protocol="rest", duration=20)
    [(name, fig)] = plots.trajectories(s.trajectory, s.beat_readings, sites=("ao", "sa"))
    assert name == "sim_trajectories.png" and len(fig.axes) == 2
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert {"sbp_ao", "dbp_ao", "map_ao"} <= set(labels)
    plt.close(fig)


def test_study_figures():
    s = cvsid.study(text="""model = "open-loop"
[protocol]
duration_s = 3
[parameters]
R_Sar = [1.0e8, 1.5e8]
K_Sao = [4e8, 5e8]
[design]
type = "morris"
r = 3
levels = 4
[[outputs]]
kind = "max"
observable = "p_ao"
window = "all"
""")
    assert names(plots.study_morris(s.indices)) == ["study_morris_p_ao_max.png"]
    assert names(plots.study_sobol(s.indices)) == []  # a Morris design has no Sobol indices
    assert names(plots.study_scatter(s.table)) == ["study_scatter_p_ao_max.png"]


def test_cvsid_plot_draws_through_the_package(fitted, tmp_path):
    _, path, _ = fitted
    out = tmp_path / "figs"
    run_exe("plot", path, "--out", str(out))
    assert {"fit_traces_1.png", "fit_estimates.png", "fit_starts_1.png", "fit_correlation_1.png"} <= set(os.listdir(out))
    # The same command as a module of the package.
    r = subprocess.run(["/usr/bin/python3", "-m", "cvsid.plot_command", path, "--out", str(tmp_path / "m")],
                       capture_output=True, text=True, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "m")) == sorted(os.listdir(out))


def lines_by_label(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def test_simulation_figures_of_each_model_from_the_readers(tmp_path):
    # Each model's figures drawn from the file's frames: the set `cvsid plot` draws, and the
    # lines hold the frames' columns (points = rows).
    a, d, c = str(tmp_path / "a.h5"), str(tmp_path / "d.h5"), str(tmp_path / "c.h5")
    cvsid.simulate("open-loop", beats=10, out=a)
    cvsid.simulate("closed-loop", protocol="rest", duration=20, out=d)
    cvsid.simulate("controller", inputs={"time_s": [0.0, 100.0], "p_ref_mmHg": [93.0, 110.0]}, out=c)
    run_exe("baroreflex", "--bp", os.path.join(SYNTHETIC, "P00100_beat.csv"), "--out", str(tmp_path / "b.h5"))
    expected = {
        a: ["fig_3_6_ventricular_inputs.png", "fig_3_7_systemic_pulmonary.png", "fig_sim_full_run.png",
            "fig_sim_beatwise_bp.png"],
        d: ["fig_closed_loop.png", "fig_closed_loop_last_beats.png", "fig_sim_beatwise_bp.png"],
        c: ["fig_4_12_controller.png"],  # no heartbeat: no readings
        str(tmp_path / "b.h5"): ["fig_4_9_baroreflex.png", "fig_baroreflex_signals.png"],
    }
    for path, want in expected.items():
        assert names(plots.simulation(cvsid.read_simulation(path), cvsid.read_simulation_readings(path))) == want, path

    traj, rd = cvsid.read_simulation(d), cvsid.read_simulation_readings(d)
    [(_, fig)] = plots.beatwise(rd)
    got = lines_by_label(fig.axes[0])
    assert len(got) == 6  # sbp, dbp, map at ao and sa
    for n in ("sbp_ao", "dbp_sa", "map_ao"):
        line = [v for k, v in got.items() if k.startswith(n + " ")][0]
        assert list(line.get_xdata()) == list(rd["reading_time_s"]) and list(line.get_ydata()) == list(rd[n])
    plt.close(fig)
    [(_, fig)] = plots.closed_loop(traj, rd)
    assert [ax.get_title() for ax in fig.axes] == ["(a) arterial pressures", "(b) LV contractility", "(c) heart rate",
                                                   "(d) workload"]
    marks = lines_by_label(fig.axes[0])["sbp_ao (beat-wise reading)"]
    assert list(marks.get_ydata()) == list(rd["sbp_ao"])
    hr = lines_by_label(fig.axes[2])["HR"]
    assert len(hr.get_xdata()) == len(traj) and list(hr.get_ydata()) == list(traj["hr"])
    plt.close(fig)

    # The last-beats figures show the samples of the last three beats (p_lv onsets), no others.
    traj_a = cvsid.read_simulation(a)
    [(_, fig)] = plots.ventricular_inputs(traj_a)
    plv = lines_by_label(fig.axes[0])["p_lv (left ventricle)"]
    t0, t1 = plots.last_beats_window(traj_a)
    inside = traj_a[(traj_a.index >= t0) & (traj_a.index <= t1)]
    assert list(plv.get_xdata()) == list(inside.index) and list(plv.get_ydata()) == list(inside["p_lv"])
    T = cvsid.params("open-loop").loc["T", "default"]
    assert t1 == traj_a.index[-1] and abs((t1 - t0) - 3 * T) < 0.1 * T
    plt.close(fig)

    traj_c = cvsid.read_simulation(c)
    [(_, fig)] = plots.controller(traj_c)
    assert list(lines_by_label(fig.axes[0])["p_ref (reference)"].get_ydata()) == list(traj_c["p_ref"])
    assert "alpha" in fig._suptitle.get_text()
    plt.close(fig)


def test_simulation_figures_from_a_result_and_from_its_file_are_the_same(tmp_path):
    out = str(tmp_path / "d.h5")
    s = cvsid.simulate("closed-loop", protocol="rest", duration=20, out=out)
    assert names(plots.simulation(s.trajectory, s.beat_readings)) == \
        names(plots.simulation(cvsid.read_simulation(out), cvsid.read_simulation_readings(out)))


def test_batch_figures_from_the_readers(tmp_path):
    out = str(tmp_path / "b.h5")
    cvsid.simulate_batch("closed-loop", {"K2": [0.3, 0.4, 0.5, 0.6, 0.7]}, protocol="rest", duration=30, out=out)
    readings, table = cvsid.read_batch_readings(out), cvsid.read_batch(out)
    assert (table["status"] == 0).all()
    R = readings["reading_time_s"].nunique()
    [(name, fig)] = plots.batch_traces(readings, table)
    assert name == "batch_bp_traces.png" and len(fig.axes) == 2  # one panel per site
    ao = fig.axes[0].get_lines()
    # Per name (SBP, DBP, MAP): one thin line per instance with R points, then the median.
    assert len(ao) == 3 * (5 + 1) and all(len(line.get_xdata()) == R for line in ao)
    median = lines_by_label(fig.axes[0])["sbp_ao: median of 5 instances"]
    assert list(median.get_ydata()) == list(readings.groupby("reading_time_s")["sbp_ao"].median())
    plt.close(fig)
    # An instance whose status is not 0 is left out of the lines and of the histograms.
    table.loc[table["instance_id"] == "2", "status"] = 2
    [(_, fig)] = plots.batch_traces(readings, table)
    assert len(fig.axes[0].get_lines()) == 3 * (4 + 1)
    plt.close(fig)
    [(name, fig)] = plots.batch_hist(readings, table)
    assert name == "batch_hist_final.png"
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 6 and all(sum(p.get_height() for p in ax.patches) == 4 for ax in visible)
    plt.close(fig)


def test_population_frames_and_figures(tmp_path):
    # The bundled 6 synthetic patients, first 20 s: K2 random with an age term, Emin_lv shared.
    out = str(tmp_path / "pop.h5")
    run_exe("--threads", "2", "fit", "--population", "--cohort", os.path.join(SYNTHETIC, "patients.csv"), "--until",
            "20", "--random", "K2", "--covariates", "K2: age", "--fixed", "Emin_lv", "--out", out)
    pop = cvsid.read_population(out)
    assert list(pop["theta"]["name"]) == ["K2:intercept", "K2:age", "Emin_lv"]
    assert len(pop["patients"]) == 6 and set(pop["patients"]["sex"]) <= {"M", "F"}
    assert set(pop["readings"]["kind"]) == {"SBP", "DBP"}
    # one row per outer iteration, ending at the reported -2LL (docs/schema.md)
    assert len(pop["iterations"]) == pop["attrs"]["outer_iterations"]
    assert pop["iterations"]["m2ll"].iloc[-1] == pytest.approx(pop["attrs"]["m2ll"], abs=1e-9)
    assert set(pop["iterations"]["newton"]) <= {0, 1}
    # one random effect: Omega is omega^2, no correlation to report (population_version 4)
    assert pop["attrs"]["population_version"] == 4 and pop["attrs"]["omega_structure"] == "diagonal"
    assert len(pop["scm"]) == 0  # no --scm
    assert pop["omega"].loc["K2", "K2"] == pytest.approx(pop["random"]["omega"].iloc[0] ** 2, rel=1e-12)
    assert len(pop["correlations"]) == 0
    # individual estimate = population value x exp(eta)
    p = pop["patients"]
    assert (p["K2"] / p["K2_pop"]).tolist() == pytest.approx(list(np.exp(p["K2_eta"])), rel=1e-9)
    from cvsid import population
    assert names(population.figures(pop)) == ["population_K2_vs_age.png", "population_obs_vs_pred.png",
                                              "population_residuals_vs_age.png"]


def test_population_scm_frame(tmp_path):
    # The 6 synthetic patients' first 20 s, K2 random, --scm over age: the base model, age tested
    # forward (it enters: p 0.004 measured) and backward (kept: p < 0.01); every row's p-value is
    # chi-square's (df 1) of its delta; the written model is the final one.
    out = str(tmp_path / "scm.h5")
    run_exe("--threads", "2", "fit", "--population", "--cohort", os.path.join(SYNTHETIC, "patients.csv"), "--until",
            "20", "--random", "K2", "--scm", "K2: age", "--out", out)
    pop = cvsid.read_population(out)
    s = pop["scm"]
    assert list(s["phase"]) == ["base", "forward", "backward"] and list(s["relation"]) == ["", "K2:age", "K2:age"]
    assert list(s["accepted"]) == [False, True, False] and list(s["model"]) == ["", "K2: age", ""]
    assert s.attrs["candidates"] == "K2: age" and s.attrs["p_forward"] == 0.05 and s.attrs["p_backward"] == 0.01
    assert s.attrs["final_model"] == "K2: age" and s.attrs["models_fitted"] == 2
    tested = s[s["phase"] != "base"]
    assert list(tested["p_value"]) == pytest.approx([math.erfc(math.sqrt(max(d, 0) / 2)) for d in tested["delta"]],
                                                    rel=1e-9)
    assert list(pop["theta"]["name"]) == ["K2:intercept", "K2:age"]
    assert pop["attrs"]["m2ll"] == s["m2ll"].iloc[1]

    # Killed before writing /population: --resume takes every model from its checkpoints (each
    # had ended) and the search ends as the uninterrupted one.
    import h5py
    part = out + ".part"
    os.replace(out, part)
    with h5py.File(part, "a") as f:
        del f["population"]
    _, err = run_exe("--threads", "2", "fit", "--population", "--cohort", os.path.join(SYNTHETIC, "patients.csv"),
                     "--until", "20", "--random", "K2", "--scm", "K2: age", "--resume", "--out", out)
    assert err.count("(finished: outputs only)") == 2
    again = cvsid.read_population(out)["scm"]
    assert list(again["accepted"]) == list(s["accepted"])
    assert list(again["m2ll"]) == pytest.approx(list(s["m2ll"]), abs=0.01)


def test_population_diagnostics_frames_figures_and_bootstrap_resume(tmp_path):
    # The 6 synthetic patients' first 20 s, K2 random: a VPC by sex and a 3-replicate bootstrap.
    import h5py
    out = str(tmp_path / "pop.h5")
    args = ["--threads", "2", "fit", "--population", "--cohort", os.path.join(SYNTHETIC, "patients.csv"), "--until",
            "20", "--random", "K2", "--vpc", "20", "--vpc-strata", "sex", "--bootstrap", "3", "--seed", "11"]
    run_exe(*args, "--out", out)
    pop = cvsid.read_population(out)
    d = cvsid.read_population_diagnostics(out)
    r = d["readings"]
    assert len(r) == len(pop["readings"]) and np.isfinite(r["cwres"]).all() and np.isfinite(r["pred_sim"]).all()
    # IWRES = (observed - IPRED) / sigma (docs/schema.md)
    assert list(r["iwres"]) == pytest.approx(list((r["observed"] - r["ipred"]) / pop["attrs"]["sigma_mmHg"]), rel=1e-9)
    v = d["vpc"]
    assert set(v["stratum"]) == set(pop["patients"]["sex"]) and set(v["kind"]) == {"SBP", "DBP"}
    assert v["n_obs"].sum() == len(r) and set(r["vpc_bin"]) == set(range(len(v)))
    assert (v["sim_p05_low"] <= v["sim_p05_high"]).all() and (v["sim_p05"] <= v["sim_p95"]).all()
    assert len(d["vpc_replicates"]) == 20 * len(v)
    assert d["attrs"]["vpc_replicates"] == 20 and 0 <= d["attrs"]["vpc_coverage90"] <= 1
    b = d["bootstrap"]
    assert list(b["param"]) == ["K2:intercept", "omega:K2", "sigma"]
    assert (b["percentile_low"] <= b["median"]).all() and (b["median"] <= b["percentile_high"]).all()
    reps = d["bootstrap_replicates"]
    assert list(reps["index"]) == [0, 1, 2]
    from cvsid import population
    assert names(population.diagnostic_figures(d)) == [
        "population_vpc_F_DBP.png", "population_vpc_F_SBP.png", "population_vpc_M_DBP.png", "population_vpc_M_SBP.png",
        "population_cwres.png", "population_eta_qq.png", "population_eta_vs_covariates.png", "population_bootstrap.png"]

    # A run killed after two bootstrap replicates (its OUT.part has them, no /population yet):
    # --resume runs only the third, and the file ends as the uninterrupted one.
    part = out + ".part"
    os.replace(out, part)
    with h5py.File(part, "a") as f:
        del f["population"]
        del f["population_progress/bootstrap/replicate_000002"]
    _, err = run_exe(*args, "--resume", "--out", out)
    assert "2 bootstrap replicate(s) already done" in err and "bootstrap replicate 3/3" in err
    assert "bootstrap replicate 1/3" not in err
    again = cvsid.read_population_diagnostics(out)["bootstrap_replicates"]
    for col in ("K2:intercept", "omega:K2", "sigma"):
        assert list(again[col]) == pytest.approx(list(reps[col]), rel=1e-6)
