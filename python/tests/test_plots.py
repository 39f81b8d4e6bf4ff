"""cvsid.plots draws from the readers' frames and from the results of cvsid.fit / cvsid.study
alike; `cvsid plot` draws through the package (scripts/plot.py runs cvsid.plot)."""
import os
import subprocess

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

import cvsid  # noqa: E402
from cvsid import plots  # noqa: E402
from conftest import run_exe  # noqa: E402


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
    r = subprocess.run(["/usr/bin/python3", "-m", "cvsid.plot", path, "--out", str(tmp_path / "m")],
                       capture_output=True, text=True, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "m")) == sorted(os.listdir(out))
