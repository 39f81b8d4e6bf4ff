"""Recordings: cvsid.read_wfdb (the reader behind `cvsid import wfdb`, no file written) gives the
content of a signals file (`cvsid import wfdb RECORD --signals F.h5`, read by cvsid.read_signals),
and cvsid.plots / `cvsid plot` draw the pressure channel with its beats.

Reference: the bundled MIMIC record 041s (data/sets/mimic_041, multi-segment, 7 signals, 16 s at
125 Hz; ECG at 500 Hz): the header numbers (initial values, gains, baselines) and the 24 beats of
tests/test_data_wfdb.cpp."""
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

import cvsid  # noqa: E402
from cvsid import plots  # noqa: E402
from conftest import SRC, run_exe  # noqa: E402

MIMIC = os.path.join(SRC, "data", "sets", "mimic_041", "041s")


@pytest.fixture(scope="module")
def signals_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("record")
    out = str(tmp / "041s.h5")
    run_exe("import", "wfdb", MIMIC, "--signals", out)
    return out, tmp


def test_read_wfdb_gives_the_signals_file(signals_file):
    out, _ = signals_file
    mem, disk = cvsid.read_wfdb(MIMIC), cvsid.read_signals(out)
    assert mem.attrs == disk.attrs
    assert mem.attrs["base_time"] == "8:26:04" and mem.attrs["n_frames"] == 2000
    pd.testing.assert_frame_equal(mem.channels, disk.channels)
    assert sorted(mem.signals) == sorted(disk.signals) == [125.0, 500.0]
    for fs in mem.signals:
        pd.testing.assert_frame_equal(mem.signals[fs], disk.signals[fs], check_exact=True)
    for k in mem.calibration:
        pd.testing.assert_frame_equal(mem.calibration[k], disk.calibration[k], check_dtype=False)
    pd.testing.assert_frame_equal(mem.segments, disk.segments, check_dtype=False)
    pd.testing.assert_frame_equal(mem.beats, disk.beats, check_exact=True)
    assert mem.beats.attrs == disk.beats.attrs


def test_signals_are_the_records_in_physical_units():
    rec = cvsid.read_wfdb(MIMIC + ".hea")
    assert list(rec.channels["name"]) == ["III", "I", "V", "ABP", "PAP", "PLETH", "RESP"]
    abp = rec.signal("ABP")
    assert abp.index.name == "time_s" and abp.index[125] == 1.0 and len(abp) == 2000
    assert abp.iloc[0] == (-242 + 1600) / 20 and abp.iloc[1000] == (-715 + 1600) / 20  # initial values
    assert rec.signals[500.0].shape == (8000, 3)  # III, I, V: 212x4
    assert int(rec.signal("I").isna().sum()) == 1  # the one invalid code of 041s02
    assert rec.channels.loc[3, "gain"] == 20 and rec.channels.loc[3, "baseline"] == -1600
    assert list(rec.segments["name"]) == ["041s01", "041s02"]
    # Digital values back from the calibration: integers, within 12 bits.
    cal = rec.calibration[3]
    adu = abp.to_numpy() * cal["gain"][0] + cal["baseline"][0]
    assert np.array_equal(adu, np.round(adu)) and adu.min() >= -2048 and adu.max() <= 2047
    assert (rec.beats["verdict"] == "accepted").sum() == 24 and rec.beats.attrs["channel"] == "ABP"
    assert rec.warnings == []
    assert "24 accepted beats" in repr(rec)


def test_read_wfdb_errors_are_the_readers():
    with pytest.raises(cvsid.InputError, match="nosuch.hea: WFDB header not found"):
        cvsid.read_wfdb(os.path.join(SRC, "data", "sets", "mimic_041", "nosuch"))
    with pytest.raises(cvsid.InputError, match="no signal named ART"):
        cvsid.read_wfdb(MIMIC, channel="ART")
    assert cvsid.read_wfdb(MIMIC, beats=False).beats is None
    with pytest.raises(cvsid.SchemaError, match="no /record group"):
        out = os.path.join(os.environ.get("TMPDIR", "/tmp"), "sim_not_record.h5")
        run_exe("simulate", "--model", "open-loop", "--beats", "2", "--out", out, "--force")
        cvsid.read_signals(out)


def test_window_figure_marks_beats_and_colours_rejected_ones_by_reason(signals_file):
    _, tmp = signals_file
    out = str(tmp / "hr.h5")
    run_exe("import", "wfdb", MIMIC, "--signals", out, "--max-hr", "96")  # the faster beats: rejected, hr
    rec = cvsid.read_signals(out)
    b = rec.beats
    assert set(b["verdict"]) == {"accepted", "hr"}
    figures = plots.record(rec, window=(2, 8))
    assert [n for n, _ in figures] == ["record_overview.png", "record_window_2-8s.png"]
    fig = figures[1][1]
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    inside = b[(b["end_s"] >= 2) & (b["onset_s"] <= 8)]
    ok = inside[inside["verdict"] == "accepted"]
    assert list(lines["SBP"].get_xdata()) == list(ok["sbp_s"]) and list(lines["SBP"].get_ydata()) == list(ok["sbp_mmHg"])
    assert list(lines["DBP"].get_ydata()) == list(ok["dbp_mmHg"])
    onsets = np.unique(np.concatenate([inside["onset_s"], inside["end_s"]]))  # every beat's start and end
    assert list(lines["beat onset"].get_xdata()) == list(onsets[(onsets >= 2) & (onsets <= 8)])
    shaded = [p for p in ax.patches if p.get_label() == "rejected: hr" or
              np.allclose(p.get_facecolor()[:3], mcolors.to_rgb(plots.VERDICT_COLOUR["hr"]))]
    assert len(shaded) == int((inside["verdict"] == "hr").sum()) > 0
    assert ax.get_xlim() == (2.0, 8.0)
    for _, f in figures:
        plt.close(f)
    pages = plots.record_pages(rec, page_s=5)  # 16 s: pages 0-5, 5-10, 10-15, 15-16
    assert [n for n, _ in pages] == [f"record_page_{i:03d}.png" for i in (1, 2, 3, 4)]
    assert pages[-1][1].axes[0].get_xlim() == (15.0, 16.0)
    for _, f in pages:
        plt.close(f)


def test_cvsid_plot_of_a_signals_file(signals_file):
    out, tmp = signals_file
    d = str(tmp / "png")
    code, err = run_exe("plot", out, "--out", d, "--window", "120:180", check=False)  # past the 16 s record
    assert code == 2 and "starts after the end of the record (16 s)" in err
    assert not os.path.exists(d) or not os.listdir(d)  # refused before any figure
    run_exe("plot", out, "--out", d, "--window", "3:9")
    run_exe("plot", out, "--out", d)
    assert sorted(os.listdir(d)) == ["record_overview.png", "record_page_001.png", "record_window_3-9s.png"]
    code, err = run_exe("plot", out, "--out", d, "--window", "9:3", check=False)
    assert code == 2 and err == "cvsid: error: plot: --window '9:3' must be T0:T1 in seconds with 0 <= T0 < T1\n"


def test_cvsid_plot_pages_and_their_limit(signals_file):
    out, tmp = signals_file
    d = str(tmp / "pages")
    _, err = run_exe("plot", out, "--out", d, "--page", "5", "--max-pages", "2")  # 16 s: 4 pages of 5 s
    assert sorted(os.listdir(d)) == ["record_overview.png", "record_page_001.png", "record_page_002.png"]
    assert "record of 4 pages of 5 s: drew the first 2 (--max-pages N, or --window T0:T1)" in err


def test_read_wfdb_quality_rules_are_the_import_options(signals_file):
    """quality={...} sets the rules `cvsid import wfdb` sets with --min-hr etc.: the same verdicts
    as the executable's signals file written with those options."""
    _, tmp = signals_file
    out = str(tmp / "041s_strict.h5")
    run_exe("import", "wfdb", MIMIC, "--signals", out, "--min-pulse", "60", "--clip-samples", "2")
    mem = cvsid.read_wfdb(MIMIC, quality={"min_pulse": 60, "clip_samples": 2})
    disk = cvsid.read_signals(out)
    pd.testing.assert_frame_equal(mem.beats, disk.beats, check_exact=True)
    default = cvsid.read_wfdb(MIMIC).beats
    # A 60 mmHg pulse-pressure floor rejects beats the default 5 mmHg floor accepts.
    assert (mem.beats["verdict"] == "pulse").sum() > 0
    assert (mem.beats["verdict"] == "accepted").sum() < (default["verdict"] == "accepted").sum() == 24


def test_read_wfdb_quality_errors_name_the_keyword():
    with pytest.raises(cvsid.InputError, match=r"read_wfdb: quality min_pulse=-1 must be finite and >= 0"):
        cvsid.read_wfdb(MIMIC, quality={"min_pulse": -1})
    with pytest.raises(cvsid.InputError, match=r"quality min_pulse_mmHg: not a beat-quality rule \(rules: min_hr, "):
        cvsid.read_wfdb(MIMIC, quality={"min_pulse_mmHg": 10})
    with pytest.raises(cvsid.InputError, match=r"quality flat=abc: must be a number"):
        cvsid.read_wfdb(MIMIC, quality={"flat": "abc"})
