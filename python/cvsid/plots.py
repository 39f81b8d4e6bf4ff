"""Plots of cvsid results as functions of the readers' DataFrames (cvsid.readers, or the
frames of cvsid.fit / cvsid.study results): each returns a list of (file name, matplotlib
Figure), one per figure; save them with ``fig.savefig(name)`` or show them in a notebook.
`cvsid plot` (cvsid.plot_command) draws files with these functions.

    simulation(trajectory, readings)     every figure of a simulation by its model: ventricular_inputs,
                                         systemic_pulmonary, full_run (A), baroreflex, baroreflex_signals (B),
                                         controller (C), closed_loop, closed_loop_last_beats (D),
                                         observables (other), beatwise (readings)
    trajectories(trajectory, readings)   a simulation's continuous pressures behind its beat-wise readings
    batch_traces(readings, table)        every instance's readings and their median
    batch_hist(readings, table)          the distribution over instances at the last reading
    fit_traces(traces, table)            fitted model against measurements per patient (pages of 12)
    fit_estimates(table)                 estimates with 95 % intervals per patient, by status
    fit_vs_age(table)                    each estimate against age, by sex
    fit_profiles(profiles, table)        profile likelihoods per patient
    fit_starts(starts, patient_ids)      multistart waterfall per patient
    fit_correlation(correlation)         parameter correlation heatmap per patient
    study_sobol(indices), study_morris(indices)   Sobol bars, Morris mu*-sigma per output
    study_vs_age(table), study_scatter(table)     outputs against age by sex, against each factor
    tune_metrics(tune, alpha), tune_tracking(run, alpha)   controller tuning
    record(rec, window, page_s)          a recording (cvsid.read_wfdb / read_signals): record_overview (whole
                                         record, beats by verdict), record_pages (pressure with onsets, SBP/DBP
                                         marks, rejected beats coloured by reason; pages or one window)
"""
import math
import os
import re

import matplotlib.pyplot as plt
import numpy as np

PER_PAGE = 12  # panels per figure for per-patient grids
MAX_POINTS = 20000  # above this a long series is drawn as a min/max envelope
ENVELOPE_BINS = 1500
DPI = 110

SITE_LABEL = {
    "ao": "aorta", "sa": "systemic arteries", "sv": "systemic veins", "ra": "right atrium",
    "pa": "pulmonary artery", "par": "pulmonary arteries", "pv": "pulmonary veins",
    "la": "left atrium", "lv": "left ventricle", "rv": "right ventricle",
}
SEX_COLOUR = {"M": "tab:blue", "F": "tab:red"}


# units of docs/model.md parameters (as named in --set and in /fit, /study, /tune param_names)
PARAM_UNITS = {
    "K1": "–", "T1": "s", "K2": "mmHg/ml", "T2": "s", "G_h": "–", "G_n": "–", "D0": "–",
    "L1": "mmHg/ml", "ESV": "ml", "P_mid": "mmHg", "k_s": "mmHg", "alpha": "–",
    "R_c": "Ns/m^5", "K_c": "N/m^5", "I_c": "Ns^2/m^5", "R_p": "Ns/m^5", "K_p": "N/m^5",
    "K_r": "N/m^5", "I_p": "Ns^2/m^5", "Emin_lv": "mmHg/ml", "Emin_rv": "mmHg/ml",
    "Emax_rv": "mmHg/ml", "tau_map": "s", "k_w": "–", "g_w": "–", "k_v": "–",
    "G_R": "per mmHg/ml", "sigma_0": "mmHg/ml", "T": "s", "Tsys": "s", "HR": "bpm",
    "R_open": "Ns/m^5", "R_closed": "Ns/m^5", "age": "years", "sex": "code",
}


UNIT_OVERRIDE = {}  # name -> unit, from "units" attributes stored next to name lists


def unit(name):
    """Unit of an observable, output, metric or parameter name ('' when unknown)."""
    if name in UNIT_OVERRIDE:
        return UNIT_OVERRIDE[name]
    if name in PARAM_UNITS:
        return PARAM_UNITS[name]
    if re.match(r"^K_S|^K_P", name):
        return "N/m^5"
    if re.match(r"^R_S|^R_P", name):
        return "Ns/m^5"
    if re.match(r"^I_S|^I_P", name):
        return "Ns^2/m^5"
    n = name.lower()
    if n in ("b_prime", "b_b", "s", "w", "workload"):
        return "–"
    if n.endswith("_mmhg"):
        return "mmHg"
    if n.endswith("_s") or n.endswith("_time"):
        return "s"
    if "emax" in n or n == "sigma":
        return "mmHg/ml"
    if n == "hr" or n.endswith("_bpm") or n.startswith("hr_"):
        return "bpm"
    if n in ("esp", "map", "u", "p_ref") or re.match(r"^(p|sbp|dbp|map|esp)_", n) \
            or re.search(r"(^|_)(sbp|dbp|map|esp)(_|$)", n):
        return "mmHg"
    if n.startswith("q_") or n.startswith("co_") or n == "co":
        return "ml/s"
    if n.startswith("v_") or n.startswith("sv_") or n == "sv":
        return "ml"
    if "rel" in n or "index" in n or "gain" in n or "ratio" in n or "fraction" in n:
        return "–"
    return ""


def label(name):
    u = unit(name)
    return f"{name} ({u})" if u else name


def safe(name):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("_") or "x"


def series(ax, t, y, **kw):
    """Plot y(t); a series longer than MAX_POINTS is drawn as its min/max envelope over
    ENVELOPE_BINS bins (about one per pixel column), so beats stay visible as a band."""
    t = np.asarray(t, float).reshape(-1)
    y = np.asarray(y, float).reshape(-1)
    n = min(t.size, y.size)
    t, y = t[:n], y[:n]
    if n <= MAX_POINTS:
        return ax.plot(t, y, **kw)
    edges = np.linspace(0, n, ENVELOPE_BINS + 1).astype(int)
    lo = np.minimum.reduceat(np.where(np.isfinite(y), y, np.inf), edges[:-1])
    hi = np.maximum.reduceat(np.where(np.isfinite(y), y, -np.inf), edges[:-1])
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    tc = t[(edges[:-1] + edges[1:]) // 2]
    lab = kw.get("label")
    span = np.nanmax(hi) - np.nanmin(lo) if np.isfinite(hi).any() else 0.0
    banded = span > 0 and np.nanmedian(hi - lo) > 1e-3 * span
    if lab and banded:
        lab += " (min/max envelope)"
    style = {k: v for k, v in kw.items() if k in ("color", "ls", "linestyle", "alpha")}
    lw = min(float(kw.get("lw", kw.get("linewidth", 1.0))), 0.9)
    (line,) = ax.plot(tc, hi, lw=lw, label=lab, **style)
    style["color"] = line.get_color()
    if banded:
        ax.plot(tc, lo, lw=lw, **style)
        ax.fill_between(tc, lo, hi, color=style["color"], alpha=0.25, lw=0.0)
    return [line]


def headroom(ax, frac=0.28):
    """Extend the y axis upwards so a legend at the top does not hide the curves."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + frac * (hi - lo))



STATUS_STYLE = {0: ("tab:blue", "converged"), 1: ("tab:orange", "not converged"), 2: ("tab:red", "failed")}


def _grid(n, width=4.0, height=3.1):
    """A page of n panels (at most 4 per row): fig, the n axes (the rest hidden)."""
    nc = min(4, n)
    nr = math.ceil(n / nc)
    fig, axs = plt.subplots(nr, nc, figsize=(width * nc, height * nr + 0.6), squeeze=False)
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    return fig, list(axs.flat[:n])


def _pages(items):
    npages = math.ceil(len(items) / PER_PAGE)
    for page in range(npages):
        yield page, npages, items[page * PER_PAGE:(page + 1) * PER_PAGE]


def _legend(fig, axes, ncol=3):
    handles = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper right", ncol=ncol, fontsize=8)


def _yerr(est, lo, hi):
    if lo is None or hi is None:
        return None
    err = np.vstack([np.clip(est - lo, 0, None), np.clip(hi - est, 0, None)])
    return np.nan_to_num(err, nan=0.0, posinf=0.0)  # NaN bound (not identifiable): no bar


def _params(table):
    names = table.attrs.get("param_names")
    if names:
        return list(names)
    return [c for c in table.columns if f"{c}_lo" in table.columns]


def _sex_code(s):
    s = str(s).strip()
    return s.upper()[:1] if s and not s[0].isdigit() else (s or "?")


# ---------------------------------------------------------------------------------- simulation
# trajectory: cvsid.read_simulation / Simulation.trajectory (indexed by time_s, one column per
# observable, /simulation's attributes in attrs); readings: read_simulation_readings /
# Simulation.beat_readings (reading_time_s, sbp_<site>, dbp_<site>, map_<site>).


def simulation_model(trajectory):
    """The model of a simulation: its attribute, else inferred from the observables present."""
    m = trajectory.attrs.get("model")
    if m:
        return str(m)
    cols = set(trajectory.columns)
    if "p_ref" in cols or "u" in cols:
        return "controller"
    if "p_lv" in cols and ("emax" in cols or "hr" in cols):
        return "closed-loop"
    if "p_lv" in cols:
        return "open-loop"
    if "emax" in cols or "b_prime" in cols:
        return "baroreflex"
    return "unknown"


def _sim_tag(attrs):
    """ — <protocol or inputs>, and the failure of a failed run, for titles."""
    tag = ""
    for k in ("protocol", "label", "name", "inputs"):
        v = attrs.get(k)
        if v:
            tag = f" — {os.path.basename(str(v))}"
            break
    st = attrs.get("status")
    if isinstance(st, (int, float, np.integer, np.floating)) and st != 0:
        tag += f"\n[run failed, status {int(st)}: {attrs.get('message', '')}]"
    return tag


def _col(trajectory, name):
    return trajectory[name].to_numpy(dtype=float) if name in trajectory.columns else None


def last_beats_window(trajectory, nbeats=3):
    """(t0, t1) spanning the last nbeats beats, found from p_lv onsets (else from HR)."""
    t = trajectory.index.to_numpy(dtype=float)
    plv = _col(trajectory, "p_lv")
    if plv is not None and np.isfinite(plv).any() and np.ptp(plv[np.isfinite(plv)]) > 0:
        lo, hi = np.nanmin(plv), np.nanmax(plv)
        thr = lo + 0.03 * (hi - lo)
        up = np.nonzero((plv[:-1] <= thr) & (plv[1:] > thr))[0]
        if up.size >= 2:
            onsets = t[up]
            period = float(np.median(np.diff(onsets)))
            k = min(nbeats, up.size)
            t0 = onsets[-k] - 0.03 * period
            if t[-1] - onsets[-1] < 0.5 * period and up.size > k:  # last beat cut short
                t0 = onsets[-k - 1] - 0.03 * period
            return max(t0, t[0]), t[-1]
    hr = _col(trajectory, "hr")
    period = 60.0 / float(hr[-1]) if hr is not None and hr.size and hr[-1] > 0 else 0.75
    return max(t[0], t[-1] - nbeats * period), t[-1]


def _last_beats(trajectory, names, nbeats=3):
    """The samples of the last nbeats beats: (time, {name: values}) for the names present."""
    names = [n for n in names if n in trajectory.columns]
    if not names or trajectory.empty:
        return None, {}
    t0, t1 = last_beats_window(trajectory, nbeats)
    w = trajectory.loc[(trajectory.index >= t0) & (trajectory.index <= t1), names]
    return w.index.to_numpy(dtype=float), {n: w[n].to_numpy(dtype=float) for n in names}


def _pressure_figure(fig, ax, xlabel, title, name, headroom_frac=None, **legend):
    """Labels, grid and legend of a one-axis pressure figure: [(name, fig)]."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("pressure (mmHg)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if headroom_frac is not None:
        headroom(ax, headroom_frac)
    ax.legend(**legend)
    fig.tight_layout()
    return [(name, fig)]


def ventricular_inputs(trajectory):
    """Model A: the ventricular pressure inputs p_lv, p_rv over the last beats (thesis Fig 3.6)."""
    tw, d = _last_beats(trajectory, ["p_lv", "p_rv"])
    if not d:
        return []
    fig, ax = plt.subplots(figsize=(8, 4.5))
    styles = {"p_lv": dict(color="tab:red", label="p_lv (left ventricle)"),
              "p_rv": dict(color="tab:blue", label="p_rv (right ventricle)")}
    for n, y in d.items():
        ax.plot(tw, y, lw=1.4, **styles[n])
    return _pressure_figure(fig, ax, "time (s)",
                            "Ventricular pressure inputs, last beats (cf. thesis Fig 3.6)" + _sim_tag(trajectory.attrs),
                            "fig_3_6_ventricular_inputs.png", 0.2, loc="upper center", ncol=2)


def systemic_pulmonary(trajectory):
    """Model A: systemic and pulmonary pressures over the last beats (thesis Fig 3.7)."""
    sysn, puln = ["p_lv", "p_ao", "p_sa", "p_sv"], ["p_rv", "p_pa", "p_par", "p_pv"]
    tw, d = _last_beats(trajectory, sysn + puln)
    if not d:
        return []
    fig, axs = plt.subplots(2, 1, figsize=(8, 8), sharex=True)
    for ax, names, title in ((axs[0], sysn, "(a) systemic circulation"), (axs[1], puln, "(b) pulmonary circulation")):
        for n in names:
            if n in d:
                site = n[2:]
                ax.plot(tw, d[n], "--" if site in ("lv", "rv") else "-", lw=1.3,
                        label=f"{n} ({SITE_LABEL.get(site, site)})")
        ax.set_ylabel("pressure (mmHg)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        headroom(ax)
        ax.legend(loc="upper center", ncol=2, fontsize=8)
    axs[1].set_xlabel("time (s)")
    fig.suptitle("Systemic and pulmonary pressures, last beats (cf. thesis Fig 3.7)" + _sim_tag(trajectory.attrs),
                 fontsize=12)
    fig.tight_layout()
    return [("fig_3_7_systemic_pulmonary.png", fig)]


def full_run(trajectory):
    """The arterial and venous pressures over the whole sampled run (settling included)."""
    names = [n for n in ("p_ao", "p_sa", "p_sv", "p_pa") if n in trajectory.columns]
    if not names:
        return []
    t = trajectory.index.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for n in names:
        series(ax, t, trajectory[n].to_numpy(dtype=float), lw=0.7, label=f"{n} ({SITE_LABEL[n[2:]]})")
    return _pressure_figure(fig, ax, "time (s)",
                            "Pressures over the whole run (settling from the initial state)" + _sim_tag(trajectory.attrs),
                            "fig_sim_full_run.png", loc="upper right", fontsize=8)


def beatwise(readings):
    """Beat-wise SBP / DBP / MAP of every site, one line (with markers up to 60 readings) each."""
    names = [n for p in ("sbp_", "dbp_", "map_") for n in sorted(readings.columns) if n.startswith(p)]
    if not names or readings.empty:
        return []
    rt = readings["reading_time_s"].to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    colours = {}
    for n in names:
        kind, site = n.split("_", 1)
        c = colours.setdefault(site, f"C{len(colours)}")
        ax.plot(rt, readings[n].to_numpy(dtype=float), {"sbp": "-", "dbp": "--", "map": ":"}[kind], color=c,
                marker="o" if len(rt) <= 60 else None, ms=3, lw=1.2, label=f"{n} ({SITE_LABEL.get(site, site)})")
    return _pressure_figure(fig, ax, "reading time (s)",
                            "Beat-wise systolic / diastolic / mean pressure" + _sim_tag(readings.attrs),
                            "fig_sim_beatwise_bp.png", loc="best", fontsize=8)


def _panels(trajectory, specs, fname, title, figsize=None, hook=None):
    """specs: list of (list of (name, style), ylabel, panel title); panels without data are left out."""
    specs = [s for s in specs if any(n in trajectory.columns for n, _ in s[0])]
    if not specs:
        return []
    t = trajectory.index.to_numpy(dtype=float)
    fig, axs = plt.subplots(len(specs), 1, figsize=figsize or (9, 2.8 * len(specs) + 0.8), sharex=True, squeeze=False)
    for ax, (lines, ylabel, ptitle) in zip(axs[:, 0], specs):
        for n, kw in lines:
            if n in trajectory.columns:
                series(ax, t, trajectory[n].to_numpy(dtype=float), **{"label": n, "lw": 1.2, **kw})
        ax.set_ylabel(ylabel)
        ax.set_title(ptitle, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("time (s)")
    if hook is not None:
        hook(axs[:, 0])
    fig.suptitle(title + _sim_tag(trajectory.attrs), fontsize=12)
    fig.tight_layout()
    return [(fname, fig)]


def _value_range(trajectory, name, fmt):
    y = _col(trajectory, name)
    if y is None or not np.isfinite(y).any():
        return ""
    return f", range {fmt % np.nanmin(y)}–{fmt % np.nanmax(y)}"


def baroreflex(trajectory):
    """Model B: MAP input, contractility Emax and end-systolic pressure (thesis Figs 4.9-4.11)."""
    r = lambda n, f: _value_range(trajectory, n, f)  # noqa: E731
    return _panels(trajectory, [
        ([("map", dict(color="tab:purple", label="MAP"))], "MAP (mmHg)",
         "(a) mean arterial pressure (input)" + r("map", "%.1f") + " mmHg"),
        ([("emax", dict(color="tab:red", label="Emax"))], "Emax (mmHg/ml)",
         "(b) LV contractility Emax" + r("emax", "%.3f") + " mmHg/ml"),
        ([("esp", dict(color="tab:green", label="ESP = Emax · 50 ml"))], "ESP (mmHg)",
         "(c) end-systolic pressure" + r("esp", "%.1f") + " mmHg"),
    ], "fig_4_9_baroreflex.png", "Forward baroreflex response (cf. thesis Fig 4.9–4.11)")


def baroreflex_signals(trajectory):
    """Model B: the S-curve output B', the baroreceptor B_b and the sympathetic activity S."""
    return _panels(trajectory, [
        ([("b_prime", dict(label="B' (S-curve output)"))], "B' (–)", "(a) baroreceptor S-curve"),
        ([("b_b", dict(label="B_b (baroreceptor output)", color="tab:orange"))], "B_b (–)", "(b) baroreceptor"),
        ([("s", dict(label="S (sympathetic activity)", color="tab:brown"))], "S (–)", "(c) sympathetic activity"),
    ], "fig_baroreflex_signals.png", "Baroreflex internal signals")


def controller(trajectory):
    """Model C: the reference, the arterial pressure it tracks and the actuator (thesis Fig 4.12)."""
    alpha = trajectory.attrs.get("alpha")
    tag = f" (alpha = {alpha:g})" if isinstance(alpha, (int, float, np.integer, np.floating)) else ""
    return _panels(trajectory, [
        ([("p_ref", dict(color="black", ls="-", label="p_ref (reference)")),
          ("p_sa", dict(color="tab:red", ls="--", label="p_sa (systemic arteries)"))],
         "pressure (mmHg)", "(a) reference and arterial pressure"),
        ([("u", dict(color="tab:blue", label="u (LV actuator pressure)"))], "u (mmHg)", "(b) actuator"),
    ], "fig_4_12_controller.png", "Overwhelming controller tracking (cf. thesis Fig 4.12)" + tag)


def closed_loop(trajectory, readings=None):
    """Model D over its protocol: arterial pressures (with the beat-wise SBP/DBP of the aorta as
    markers), contractility, heart rate and workload."""
    specs = [
        ([("p_ao", dict(color="tab:red", lw=0.6, label="p_ao (aorta)")),
          ("p_sa", dict(color="tab:orange", lw=0.6, label="p_sa (systemic arteries)"))],
         "pressure (mmHg)", "(a) arterial pressures"),
        ([("emax", dict(color="tab:purple", label="Emax"))], "Emax (mmHg/ml)", "(b) LV contractility"),
        ([("hr", dict(color="tab:green", label="HR"))], "HR (bpm)", "(c) heart rate"),
    ]
    for w in ("workload", "w"):
        if w in trajectory.columns:
            specs.append(([(w, dict(color="tab:gray", label="workload"))], "workload (–)", "(d) workload"))
            break

    def overlay(axs):
        if readings is None or readings.empty:
            return
        for n, mk, c in (("sbp_ao", "v", "black"), ("dbp_ao", "^", "dimgray")):
            if n in readings.columns:
                axs[0].plot(readings["reading_time_s"], readings[n], mk, color=c, ms=3.5, ls="none",
                            label=f"{n} (beat-wise reading)")
        axs[0].legend(loc="best", fontsize=8)

    return _panels(trajectory, specs, "fig_closed_loop.png", "Closed loop (model D) over the protocol", hook=overlay)


def closed_loop_last_beats(trajectory):
    """Model D: the ventricular and arterial pressures over the last beats."""
    names = ["p_lv", "p_ao", "p_sa", "p_rv", "p_pa"]
    tw, d = _last_beats(trajectory, names)
    if not d:
        return []
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for n in names:
        if n in d:
            ax.plot(tw, d[n], "--" if n in ("p_lv", "p_rv") else "-", lw=1.2, label=f"{n} ({SITE_LABEL[n[2:]]})")
    return _pressure_figure(fig, ax, "time (s)", "Closed loop: pressures over the last beats" + _sim_tag(trajectory.attrs),
                            "fig_closed_loop_last_beats.png", 0.28, loc="upper center", ncol=3, fontsize=8)


def observables(trajectory):
    """Every observable, one panel per unit (at most 6): a simulation of an unknown model."""
    groups = {}
    for n in sorted(trajectory.columns):
        groups.setdefault(unit(n) or "value", []).append(n)
    specs = [([(n, {}) for n in ns], f"({u})" if u != "value" else "value", u) for u, ns in groups.items()]
    return _panels(trajectory, specs[:6], "fig_sim_observables.png",
                   f"Simulation observables (model {simulation_model(trajectory)!r})")


# The figures of each model's simulation (beatwise() is drawn for every model).
SIMULATION_FIGURES = {
    "open-loop": (ventricular_inputs, systemic_pulmonary, full_run),
    "baroreflex": (baroreflex, baroreflex_signals),
    "controller": (controller,),
    "closed-loop": (closed_loop, closed_loop_last_beats),
}


def simulation(trajectory, readings=None):
    """Every figure of a simulation (by its model), as `cvsid plot` draws a /simulation file."""
    figures = []
    for fn in SIMULATION_FIGURES.get(simulation_model(trajectory), (observables,)):
        figures += fn(trajectory, readings) if fn is closed_loop else fn(trajectory)
    if readings is not None:
        figures += beatwise(readings)
    return figures


# -------------------------------------------------------------------------------------- /batch
# readings: cvsid.read_batch_readings / Batch.readings (one row per instance and reading time);
# table: read_batch / Batch.table (instance_id, status): instances whose status is not 0 are left out.


def _batch_ok(readings, table):
    ids = list(dict.fromkeys(readings["instance_id"]))
    if table is None or "status" not in table.columns:
        return ids
    bad = set(table.loc[table["status"] != 0, "instance_id"])
    return [i for i in ids if i not in bad]


def _batch_names(readings):
    return [c for c in readings.columns if c not in ("instance_id", "reading_time_s")]


def batch_traces(readings, table=None, max_lines=200):
    """Every instance's beat-wise readings (thin, at most max_lines per name) and their median
    (thick): one panel per site with SBP / DBP / MAP, else one per observable (at most 6)."""
    names = _batch_names(readings)
    bp = [n for n in names if re.match(r"^(sbp|dbp|map)_", n)]
    if bp:
        sites = sorted({n.split("_", 1)[1] for n in bp})
        panels = [(SITE_LABEL.get(s, s), "pressure (mmHg)", [n for n in bp if n.split("_", 1)[1] == s]) for s in sites]
    else:
        panels = [(n, label(n), [n]) for n in names[:6]]
    ok = _batch_ok(readings, table)
    if not panels or readings.empty:
        return []
    rows = readings[readings["instance_id"].isin(ok)]
    fig, axs = plt.subplots(len(panels), 1, figsize=(9, 3.6 * len(panels) + 0.6), squeeze=False, sharex=True)
    for ax, (ptitle, ylab, ns) in zip(axs[:, 0], panels):
        for k, n in enumerate(ns):
            c = f"C{k}"
            for _, g in list(rows.groupby("instance_id", sort=False))[:max_lines]:
                ax.plot(g["reading_time_s"], g[n], color=c, lw=0.6, alpha=0.3)
            if len(ok):
                med = rows.groupby("reading_time_s", sort=True)[n].median()
                ax.plot(med.index, med.to_numpy(), color=c, lw=2.0, label=f"{n}: median of {len(ok)} instances")
        ax.set_ylabel(ylab)
        ax.set_title(ptitle, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("reading time (s)")
    fig.suptitle("Batch: per-instance beat-wise readings (thin) and median (thick)", fontsize=12)
    fig.tight_layout()
    return [("batch_bp_traces.png", fig)]


def batch_hist(readings, table=None):
    """The distribution over instances of each observable at the last reading (at most 12)."""
    names = _batch_names(readings)[:12]
    if not names or readings.empty:
        return []
    last = readings[readings["instance_id"].isin(_batch_ok(readings, table))].groupby("instance_id", sort=False).last()
    nc = min(3, len(names))
    nr = math.ceil(len(names) / nc)
    fig, axs = plt.subplots(nr, nc, figsize=(4 * nc, 3.3 * nr), squeeze=False)
    for ax in axs.flat[len(names):]:
        ax.set_visible(False)
    for ax, n in zip(axs.flat, names):
        v = last[n].to_numpy(dtype=float) if n in last.columns else np.zeros(0)
        v = v[np.isfinite(v)]
        ax.hist(v, bins=max(5, min(40, int(np.sqrt(max(v.size, 1))) * 2)), color="tab:blue", alpha=0.75,
                edgecolor="white", label=f"n = {v.size}")
        ax.set_xlabel(label(n))
        ax.set_ylabel("instances")
        ax.set_title(f"{n} at the last reading", fontsize=10)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("Batch: distribution over instances", fontsize=12)
    fig.tight_layout()
    return [("batch_hist_final.png", fig)]


def trajectories(trajectory, readings, sites=("ao",), title="Simulation"):
    """The continuous pressure p_<site> of a simulation behind its beat-wise SBP/DBP/MAP readings.
    trajectory: cvsid.read_simulation / Simulation.trajectory; readings: read_simulation_readings /
    Simulation.beat_readings."""
    sites = [s for s in sites if f"p_{s}" in trajectory.columns]
    if not sites:
        return []
    fig, axs = plt.subplots(len(sites), 1, figsize=(10, 3.8 * len(sites) + 0.5), squeeze=False, sharex=True)
    for ax, site in zip(axs[:, 0], sites):
        series(ax, trajectory.index.to_numpy(), trajectory[f"p_{site}"].to_numpy(), color="0.6", lw=0.6,
               label=f"p_{site} (continuous)")
        for kind, c in (("sbp", "tab:red"), ("dbp", "tab:blue"), ("map", "black")):
            col = f"{kind}_{site}"
            if col in readings.columns:
                ax.plot(readings["reading_time_s"], readings[col], "o-", color=c, ms=3, lw=1.2, label=col)
        ax.set_ylabel(f"{SITE_LABEL.get(site, site)} (mmHg)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"{title}: pressure and beat-wise readings", fontsize=12)
    fig.tight_layout()
    return [("sim_trajectories.png", fig)]


# ---------------------------------------------------------------------------------------- /fit


def _patient_title(table, pid):
    if table is None or "patient_id" not in table.columns or pid not in set(table["patient_id"]):
        return str(pid)
    row = table[table["patient_id"] == pid].iloc[0]
    parts = [str(pid)]
    if "age" in row and np.isfinite(row["age"]):
        parts.append(f"{row['age']:.0f} y")
    if "sex" in row and isinstance(row["sex"], str) and row["sex"]:
        parts.append(row["sex"])
    if "rmse_mmHg" in row and np.isfinite(row["rmse_mmHg"]):
        parts.append(f"RMSE {row['rmse_mmHg']:.1f} mmHg")
    return ", ".join(parts)


def fit_traces(traces, table=None):
    """Fitted model (lines) against the measured readings (dots) per patient, 12 per page.
    traces: cvsid.read_fit_traces / Fit.traces; table (optional, for the titles): read_fit / Fit.table."""
    ids = list(dict.fromkeys(traces["patient_id"]))
    out = []
    for page, npages, chunk in _pages(ids):
        fig, axes = _grid(len(chunk), 4.2, 3.2)
        for ax, pid in zip(axes, chunk):
            t = traces[traces["patient_id"] == pid]
            for key, c, style, lab in (("sbp_data", "tab:red", "o", "SBP data"), ("dbp_data", "tab:blue", "o", "DBP data"),
                                       ("sbp_model", "darkred", "-", "SBP model"), ("dbp_model", "navy", "-", "DBP model")):
                if key not in t.columns:
                    continue
                if style == "o":
                    ax.plot(t["time_s"], t[key], style, color=c, ms=2.5, alpha=0.6, label=lab)
                else:
                    ax.plot(t["time_s"], t[key], style, color=c, lw=1.4, label=lab)
            ax.set_title(_patient_title(table, pid), fontsize=9)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("pressure (mmHg)")
            ax.grid(alpha=0.3)
        _legend(fig, axes[:1], ncol=4)
        fig.suptitle(f"Fit: model vs data per patient (page {page + 1}/{npages})", fontsize=12)
        fig.tight_layout(rect=(0, 0, 1, 0.95))
        out.append((f"fit_traces_{page + 1}.png", fig))
    return out


def fit_estimates(table):
    """Every free parameter's estimate per patient with its 95 % interval, coloured by status."""
    names = _params(table)
    if not names or not np.isfinite(table[names].to_numpy(dtype=float)).any():
        return []
    n, P = len(table), len(names)
    x = np.arange(n)
    st = table["status"].to_numpy() if "status" in table.columns else np.zeros(n)
    fig, axs = plt.subplots(P, 1, figsize=(max(7, min(18, 0.35 * n + 3)), 2.8 * P + 0.8), sharex=True, squeeze=False)
    for ax, p in zip(axs[:, 0], names):
        est = table[p].to_numpy(dtype=float)
        lo = table[f"{p}_lo"].to_numpy(dtype=float) if f"{p}_lo" in table.columns else None
        hi = table[f"{p}_hi"].to_numpy(dtype=float) if f"{p}_hi" in table.columns else None
        for code, (c, lab) in STATUS_STYLE.items():
            m = (st == code) & np.isfinite(est)
            if m.any():
                ax.errorbar(x[m], est[m], yerr=_yerr(est[m], None if lo is None else lo[m], None if hi is None else hi[m]),
                            fmt="o", ms=4, color=c, ecolor=c, elinewidth=1, capsize=2,
                            label=lab + (" (95% CI)" if lo is not None else ""))
        m = ~np.isin(st, list(STATUS_STYLE)) & (st >= 0) & np.isfinite(est)
        if m.any():
            ax.errorbar(x[m], est[m], fmt="s", color="gray", label="other status")
        ax.set_ylabel(p + (f" ({unit(p)})" if unit(p) else ""))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("patient")
    if n <= 40 and "patient_id" in table.columns:
        axs[-1, 0].set_xticks(x)
        axs[-1, 0].set_xticklabels(list(table["patient_id"]), rotation=60, ha="right", fontsize=7)
    fig.suptitle("Fit: estimates per patient with 95% confidence intervals", fontsize=12)
    fig.tight_layout()
    return [("fit_estimates.png", fig)]


def fit_vs_age(table):
    """Each estimate against age, men and women apart, with 95 % intervals (log axis: the fit
    works in log parameters, so the intervals are symmetric there)."""
    if "age" not in table.columns or "sex" not in table.columns or not np.isfinite(table["age"].to_numpy(dtype=float)).any():
        return []
    age = table["age"].to_numpy(dtype=float)
    sex = np.array([_sex_code(s) for s in table["sex"]])
    st = table["status"].to_numpy() if "status" in table.columns else np.zeros(len(table))
    out = []
    for p in _params(table):
        est = table[p].to_numpy(dtype=float)
        lo = table[f"{p}_lo"].to_numpy(dtype=float) if f"{p}_lo" in table.columns else None
        hi = table[f"{p}_hi"].to_numpy(dtype=float) if f"{p}_hi" in table.columns else None
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for s in sorted(set(sex), key=lambda v: (v not in SEX_COLOUR, v)):
            m = (sex == s) & (st != 2) & (st >= 0) & np.isfinite(est) & np.isfinite(age)
            if not m.any():
                continue
            lab = {"M": "men", "F": "women"}.get(s, f"sex {s}")
            ax.errorbar(age[m], est[m], yerr=_yerr(est[m], None if lo is None else lo[m], None if hi is None else hi[m]),
                        fmt="o", ms=4, color=SEX_COLOUR.get(s, "gray"), elinewidth=0.8, capsize=2, alpha=0.8,
                        label=f"{lab} (n = {int(m.sum())})")
        ax.set_xlabel("age (years)")
        ax.set_ylabel(label(p))
        shown = est[(st != 2) & np.isfinite(est)]
        if shown.size and (shown > 0).all():
            ax.set_yscale("log")
        ax.set_title(f"Fit: {p} vs age by sex (95% CI)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        out.append((f"fit_{safe(p)}_vs_age.png", fig))
    return out


def fit_profiles(profiles, table=None, threshold=3.841):
    """Profile likelihood (delta chi-square) of each parameter per patient, the 95 % threshold
    and the estimate. profiles: cvsid.read_fit_profiles / Fit.profiles."""
    out = []
    for p in list(dict.fromkeys(profiles["param"])):
        pp = profiles[profiles["param"] == p]
        ids = list(dict.fromkeys(pp["patient_id"]))
        for page, npages, chunk in _pages(ids):
            fig, axes = _grid(len(chunk))
            for ax, pid in zip(axes, chunk):
                r = pp[pp["patient_id"] == pid]
                ax.plot(r["value"], r["chi2"], "o-", ms=3, lw=1.2, color="tab:blue", label="profile χ²")
                if threshold is not None:
                    th = threshold(pid) if callable(threshold) else threshold
                    ax.axhline(th, color="tab:red", ls="--", lw=1, label="threshold")
                if table is not None and p in table.columns and pid in set(table["patient_id"]):
                    ax.axvline(float(table.loc[table["patient_id"] == pid, p].iloc[0]), color="gray", ls=":", lw=1,
                               label="estimate")
                ax.set_title(str(pid), fontsize=9)
                ax.set_xlabel(p + (f" ({unit(p)})" if unit(p) else ""))
                ax.set_ylabel("χ² (–)")
                ax.grid(alpha=0.3)
            _legend(fig, axes[:1])
            fig.suptitle(f"Fit: profile likelihood of {p} (page {page + 1}/{npages})", fontsize=12)
            fig.tight_layout(rect=(0, 0, 1, 0.94))
            out.append((f"fit_profile_{safe(p)}_{page + 1}.png", fig))
    return out


def fit_starts(starts):
    """Waterfall of the multistart starts per patient: costs sorted ascending; a plateau of equal
    lowest costs means the optimum was found from several starts. starts: read_fit_starts / Fit.starts."""
    run = starts[starts["status"] >= 0]
    ids = list(dict.fromkeys(run.sort_values("patient_index", kind="stable")["patient_id"]))
    out = []
    for page, npages, chunk in _pages(ids):
        fig, axes = _grid(len(chunk))
        for ax, pid in zip(axes, chunk):
            r = run[run["patient_id"] == pid]
            c, st = r["cost"].to_numpy(dtype=float), r["status"].to_numpy()
            order = np.argsort(np.where(np.isfinite(c), c, np.inf), kind="stable")
            c, st = c[order], st[order]
            x = np.arange(1, c.size + 1)
            ax.plot(x, c, "-", color="gray", lw=0.8)
            for code, (col, lab) in STATUS_STYLE.items():
                k = st == code
                if k.any():
                    ax.plot(x[k], c[k], "o", color=col, ms=4, label=lab)
            fin = c[np.isfinite(c)]
            if fin.size and (fin > 0).all() and fin.max() > 10 * fin.min():
                ax.set_yscale("log")
            ax.set_title(str(pid), fontsize=9)
            ax.set_xlabel("start, sorted by cost")
            ax.set_ylabel("cost (-)")
            ax.grid(alpha=0.3)
        _legend(fig, axes)
        fig.suptitle(f"Fit: multistart waterfall per patient (page {page + 1}/{npages})", fontsize=12)
        fig.tight_layout(rect=(0, 0, 1, 0.94))
        out.append((f"fit_starts_{page + 1}.png", fig))
    return out


def fit_correlation(correlation):
    """Heatmap of the parameter correlation per patient (two or more free parameters).
    correlation: read_fit_correlation / Fit.correlation."""
    names = list(dict.fromkeys(correlation["param_i"]))
    P = len(names)
    if P < 2:
        return []
    ids = [pid for pid in dict.fromkeys(correlation["patient_id"])
           if np.isfinite(correlation.loc[correlation["patient_id"] == pid, "correlation"].to_numpy(dtype=float)).any()]
    out = []
    for page, npages, chunk in _pages(ids):
        fig, axes = _grid(len(chunk))
        im = None
        for ax, pid in zip(axes, chunk):
            c = correlation.loc[correlation["patient_id"] == pid, "correlation"].to_numpy(dtype=float).reshape(P, P)
            im = ax.imshow(np.ma.masked_invalid(c), vmin=-1, vmax=1, cmap="RdBu_r")
            ax.set_xticks(range(P))
            ax.set_yticks(range(P))
            ax.set_xticklabels(names, rotation=60, fontsize=7)
            ax.set_yticklabels(names, fontsize=7)
            if P <= 6:
                for a in range(P):
                    for b in range(P):
                        if np.isfinite(c[a, b]):
                            ax.text(b, a, f"{c[a, b]:.2f}", ha="center", va="center", fontsize=7)
            ax.set_title(str(pid), fontsize=9)
        fig.colorbar(im, ax=axes, shrink=0.8, label="correlation (-)")
        fig.suptitle(f"Fit: parameter correlation per patient (page {page + 1}/{npages})", fontsize=12)
        out.append((f"fit_correlation_{page + 1}.png", fig))
    return out


# -------------------------------------------------------------------------------------- /study


def _outputs_of(indices):
    return list(dict.fromkeys(indices["output"]))


def study_sobol(indices):
    """First-order and total Sobol indices of every factor, one bar chart per output.
    indices: cvsid.read_study_indices / Study.indices (Saltelli designs)."""
    if "S1" not in indices.columns or "ST" not in indices.columns:
        return []
    out = []
    for o in _outputs_of(indices):
        r = indices[indices["output"] == o]
        pn = list(r["param"])
        x = np.arange(len(pn))
        w = 0.38
        c1 = r["S1_conf"].to_numpy() if "S1_conf" in r.columns else None
        cT = r["ST_conf"].to_numpy() if "ST_conf" in r.columns else None
        fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(pn) + 2), 4.5))
        ax.bar(x - w / 2, r["S1"], w, yerr=c1, capsize=3, color="tab:blue", label="S1 (first order)")
        ax.bar(x + w / 2, r["ST"], w, yerr=cT, capsize=3, color="tab:orange", label="ST (total)")
        ax.set_xticks(x)
        ax.set_xticklabels(pn, rotation=30 if len(pn) > 6 else 0, ha="right" if len(pn) > 6 else "center")
        ax.set_xlabel("parameter")
        ax.set_ylabel("Sobol index (–)")
        ax.axhline(0, color="black", lw=0.6)
        ax.set_title(f"Sobol indices of {o}" + (f" ({unit(o)})" if unit(o) else "")
                     + (" with 95% CI" if c1 is not None or cT is not None else ""))
        ax.grid(alpha=0.3, axis="y")
        ax.legend(loc="best")
        fig.tight_layout()
        out.append((f"study_sobol_{safe(o)}.png", fig))
    return out


def study_morris(indices):
    """Morris screening: sigma against mu* of every factor, one chart per output (Morris designs)."""
    if "mu_star" not in indices.columns or "sigma" not in indices.columns:
        return []
    out = []
    for o in _outputs_of(indices):
        r = indices[indices["output"] == o]
        mu, sg = r["mu_star"].to_numpy(dtype=float), r["sigma"].to_numpy(dtype=float)
        fig, ax = plt.subplots(figsize=(6.5, 5))
        for i, p in enumerate(r["param"]):
            ax.scatter(mu[i], sg[i], s=40, color=f"C{i % 10}", label=p, zorder=3)
            ax.annotate(p, (mu[i], sg[i]), textcoords="offset points", xytext=(4, 4), fontsize=8)
        lim = np.nanmax(np.r_[mu, sg, 0.0])
        if np.isfinite(lim) and lim > 0:
            ax.plot([0, lim], [0, lim], color="gray", ls=":", lw=1, label="σ = μ*")
        u = unit(o)
        ax.set_xlabel(f"μ* (mean |elementary effect|){' (' + u + ')' if u else ''}")
        ax.set_ylabel(f"σ (std of elementary effects){' (' + u + ')' if u else ''}")
        ax.set_title(f"Morris screening of {o}")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncol=2)
        fig.tight_layout()
        out.append((f"study_morris_{safe(o)}.png", fig))
    return out


def study_vs_age(table):
    """Each output against age, by sex, with the per-age mean (samples with status 0).
    table: cvsid.read_study / Study.table (age from the factors or the covariates)."""
    if "age" not in table.columns:
        return []
    outputs = table.attrs.get("output_names") or []
    age = table["age"].to_numpy(dtype=float)
    ok = table["status"].to_numpy() == 0 if "status" in table.columns else np.ones(len(table), bool)
    if "sex" in table.columns:
        groups = np.array([_sex_code(s) if isinstance(s, str) else f"{s:g}" for s in table["sex"]])
    else:
        groups = np.array(["all"] * len(table))
    out = []
    for o in outputs:
        y_all = table[o].to_numpy(dtype=float)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, s in enumerate(sorted(set(groups))):
            m = ok & (groups == s)
            if not m.any():
                continue
            c = SEX_COLOUR.get(s, ("tab:green", "tab:purple", "tab:brown", "tab:olive")[k % 4])
            lab = {"M": "men", "F": "women"}.get(s, f"sex = {s}" if s != "all" else "all samples")
            ax.scatter(age[m], y_all[m], s=14, alpha=0.6, color=c, label=f"{lab} (n = {int(m.sum())})")
            a, y = age[m], y_all[m]
            fin = np.isfinite(a) & np.isfinite(y)
            if np.unique(a[fin]).size >= 3:  # the trend: per-age means, or a line through many ages
                ua = np.unique(a[fin])
                if ua.size <= 40:
                    ax.plot(ua, [np.mean(y[fin][a[fin] == v]) for v in ua], color=c, lw=1.5)
                else:
                    co = np.polyfit(a[fin], y[fin], 1)
                    xs = np.linspace(a[fin].min(), a[fin].max(), 50)
                    ax.plot(xs, np.polyval(co, xs), color=c, lw=1.5)
        ax.set_xlabel("age (years)")
        ax.set_ylabel(label(o))
        ax.set_title(f"Study: {o} vs age by sex")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        out.append((f"study_{safe(o)}_vs_age.png", fig))
    return out


def study_scatter(table):
    """Each output against each design factor (failed samples marked at the bottom)."""
    factors = [p for p in (table.attrs.get("param_names") or []) if p != "sex"][:PER_PAGE]
    outputs = table.attrs.get("output_names") or []
    if not factors:
        return []
    ok = table["status"].to_numpy() == 0 if "status" in table.columns else np.ones(len(table), bool)
    out = []
    for o in outputs:
        y = table[o].to_numpy(dtype=float)
        nc = min(4, len(factors))
        nr = math.ceil(len(factors) / nc)
        fig, axs = plt.subplots(nr, nc, figsize=(3.6 * nc, 3.0 * nr + 0.6), squeeze=False, sharey=True)
        for ax in axs.flat[len(factors):]:
            ax.set_visible(False)
        for ax, p in zip(axs.flat, factors):
            x = table[p].to_numpy(dtype=float)
            ax.scatter(x[ok], y[ok], s=8, alpha=0.5, color="tab:blue", label=f"{int(ok.sum())} samples")
            if (~ok).any():
                ax.scatter(x[~ok], np.full((~ok).sum(), np.nanmin(y[ok]) if ok.any() else 0), s=12, marker="x",
                           color="tab:red", label="failed")
            ax.set_xlabel(p + (f" ({unit(p)})" if unit(p) else ""))
            ax.grid(alpha=0.3)
        for r in range(nr):
            axs[r, 0].set_ylabel(label(o))
        axs.flat[0].legend(loc="best", fontsize=7)
        fig.suptitle(f"Study: {o} against each parameter", fontsize=12)
        fig.tight_layout(rect=(0, 0, 1, 0.95))
        out.append((f"study_scatter_{safe(o)}.png", fig))
    return out


# --------------------------------------------------------------------------------------- /tune


def tune_metrics(tune, alpha=None):
    """Every tuning metric against the gain alpha (one line per combination of the other grid
    axes), unstable candidates marked, the chosen alpha dashed. tune: cvsid.read_tune."""
    pn, mn = tune.attrs.get("param_names") or [], tune.attrs.get("metric_names") or []
    if not pn or not mn or tune.empty:
        return []
    G = tune[pn].to_numpy(dtype=float)
    M = tune[mn].to_numpy(dtype=float)
    unstable = tune["stable"].to_numpy() == 0 if "stable" in tune.columns else np.zeros(len(tune), bool)
    xi = pn.index("alpha") if "alpha" in pn else 0
    xname = pn[xi]
    others = [i for i in range(len(pn)) if i != xi]
    combos = np.unique(G[:, others], axis=0) if others else np.zeros((1, 0))
    if len(combos) > 8:  # too many series: colour by the first other parameter instead
        combos = None
    nc = min(3, len(mn))
    nr = math.ceil(len(mn) / nc)
    fig, axs = plt.subplots(nr, nc, figsize=(4.6 * nc, 3.6 * nr + 0.5), squeeze=False)
    for ax in axs.flat[len(mn):]:
        ax.set_visible(False)
    for q, (ax, mname) in enumerate(zip(axs.flat, mn)):
        if combos is None:
            sc = ax.scatter(G[:, xi], M[:, q], c=G[:, others[0]], s=14, cmap="viridis")
            fig.colorbar(sc, ax=ax, label=pn[others[0]])
        else:
            for k, c in enumerate(combos):
                m = np.all(G[:, others] == c, axis=1) if others else np.ones(G.shape[0], bool)
                o = np.argsort(G[m, xi])
                lab = ", ".join(f"{pn[i]} = {v:g}" for i, v in zip(others, c)) or mname
                ax.plot(G[m, xi][o], M[m, q][o], "o-", ms=3, lw=1.2, color=f"C{k}", label=lab)
        if unstable.any():
            ax.plot(G[unstable, xi], M[unstable, q], "x", color="tab:red", ms=7, mew=1.5, label="unstable closed loop")
        if alpha is not None and xname == "alpha":
            ax.axvline(alpha, color="gray", ls="--", lw=1, label=f"chosen alpha = {alpha:g}")
        ax.set_xlabel(xname + (f" ({unit(xname)})" if unit(xname) else " (–)"))
        ax.set_ylabel(label(mname) if unit(mname) else mname)
        ax.set_title(mname, fontsize=10)
        if np.all(G[:, xi] > 0) and np.nanmax(G[:, xi]) / max(np.nanmin(G[:, xi]), 1e-300) > 50:
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"Controller tuning: metrics vs {xname}", fontsize=12)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return [("tune_metrics.png", fig)]


def tune_tracking(run, alpha=None):
    """The reference run at the chosen gain: p_ref and p_sa, and the actuator pressure u.
    run: the "run" frame of cvsid.read_tune_optimum (time_s, p_ref, p_sa, u)."""
    t = run["time_s"].to_numpy()
    fig, axs = plt.subplots(2, 1, figsize=(9, 6.4), sharex=True)
    series(axs[0], t, run["p_ref"].to_numpy(), color="black", lw=1.3, label="p_ref (reference)")
    series(axs[0], t, run["p_sa"].to_numpy(), color="tab:red", ls="--", lw=1.3, label="p_sa (systemic arteries)")
    axs[0].set_ylabel("pressure (mmHg)")
    axs[0].set_title("(a) tracking", fontsize=10)
    series(axs[1], t, run["u"].to_numpy(), color="tab:blue", lw=1.2, label="u (LV actuator pressure)")
    axs[1].set_ylabel("u (mmHg)")
    axs[1].set_title("(b) actuator", fontsize=10)
    axs[1].set_xlabel("time (s)")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("Controller tuning: tracking at the chosen alpha" + (f" = {alpha:g}" if alpha is not None else ""),
                 fontsize=12)
    fig.tight_layout()
    return [("tune_optimum_tracking.png", fig)]


# ----------------------------------------------------------------------------- recordings
# Rejected beats are coloured by the detector's reason (data/abp_beats.hpp; the names come
# from the file, these are only their colours).
VERDICT_COLOUR = {"clipped": "tab:red", "flat": "tab:gray", "pressure": "tab:purple", "pulse": "tab:orange",
                  "hr": "tab:brown", "jump": "tab:pink"}


def _verdict_colour(v):
    return VERDICT_COLOUR.get(v, "tab:olive")


def record_channel(rec):
    """The signal k a recording's figures draw: the beats' channel, else the first in mmHg, else 0."""
    if rec.beats is not None:
        return int(rec.beats.attrs["signal"])
    mmhg = [k for k, u in rec.channels["units"].items() if u == "mmHg"]
    return mmhg[0] if mmhg else int(rec.channels.index[0])


def record_duration(rec):
    return float(rec.attrs["n_frames"]) / float(rec.attrs["fs_hz"])


def record_windows(rec, page_s=60.0):
    """(t0, t1) of the pages of page_s seconds that cover the recording."""
    T = record_duration(rec)
    n = max(1, math.ceil(T / page_s - 1e-9))
    return [(i * page_s, min(T, (i + 1) * page_s)) for i in range(n)]


def _record_title(rec, k):
    ch = rec.channels.loc[k]
    extra = f", {rec.attrs['base_date']} {rec.attrs.get('base_time', '')}" if rec.attrs.get("base_date") else ""
    return f"record {rec.attrs['name']}: {ch['name']} ({ch['units']}, {ch['fs_hz']:g} Hz){extra}"


def _beat_counts(beats):
    return ", ".join(f"{v} {n}" for v, n in beats["verdict"].value_counts().items())


def record_overview(rec):
    """The whole recording: its pressure channel (a min/max envelope when long) and, when beats
    were judged, every beat's SBP and DBP, the rejected ones coloured by their reason."""
    k = record_channel(rec)
    s = rec.signal(k)
    rows = 2 if rec.beats is not None else 1
    fig, axs = plt.subplots(rows, 1, figsize=(12, 3.4 * rows + 0.6), sharex=True, squeeze=False)
    ax = axs[0][0]
    series(ax, s.index.to_numpy(), s.to_numpy(), lw=0.6, color="tab:blue", label=rec.channels.loc[k, "name"])
    ax.set_ylabel(f"{rec.channels.loc[k, 'name']} ({rec.channels.loc[k, 'units']})")
    ax.legend(loc="upper right", fontsize=8)
    if rec.beats is not None:
        b = rec.beats
        ax = axs[1][0]
        ok = b["verdict"] == "accepted"
        ms = 4 if len(b) <= 2000 else 1.5  # a day of beats would merge into bands
        ax.plot(b.loc[ok, "end_s"], b.loc[ok, "sbp_mmHg"], ".", ms=ms, color="black", label="SBP (accepted)")
        ax.plot(b.loc[ok, "end_s"], b.loc[ok, "dbp_mmHg"], ".", ms=ms, color="0.5", label="DBP (accepted)")
        for v, grp in b[~ok].groupby("verdict"):
            c = _verdict_colour(v)
            ax.plot(grp["end_s"], grp["sbp_mmHg"], "x", ms=4, color=c, label=f"rejected: {v} ({len(grp)})")
            ax.plot(grp["end_s"], grp["dbp_mmHg"], "x", ms=4, color=c)
        ax.set_ylabel("beat SBP / DBP (mmHg)")
        headroom(ax, 0.25)
        ax.legend(loc="upper right", fontsize=8, ncol=4)
        ax.set_title(f"{len(b)} judged beats: {_beat_counts(b)}", fontsize=9)
    axs[-1][0].set_xlabel("time (s)")
    fig.suptitle(_record_title(rec, k), fontsize=10)
    fig.tight_layout()
    return [("record_overview.png", fig)]


def _record_window(rec, k, t0, t1, name):
    s = rec.signal(k)
    fs = float(rec.channels.loc[k, "fs_hz"])
    i0, i1 = max(0, int(math.ceil(t0 * fs - 1e-9))), min(len(s), int(math.floor(t1 * fs + 1e-9)) + 1)
    fig, ax = plt.subplots(figsize=(14, 4.8))
    t, y = s.index.to_numpy()[i0:i1], s.to_numpy()[i0:i1]
    series(ax, t, y, lw=0.8, color="tab:blue", label=rec.channels.loc[k, "name"])
    if rec.beats is not None:
        b = rec.beats
        b = b[(b["end_s"] >= t0) & (b["onset_s"] <= t1)]
        ok = b["verdict"] == "accepted"
        onsets = np.unique(np.concatenate([b["onset_s"].to_numpy(), b["end_s"].to_numpy()]))
        onsets = onsets[(onsets >= t0) & (onsets <= t1)]
        at = np.clip(np.round(onsets * fs).astype(int), 0, len(s) - 1)
        ax.plot(onsets, s.to_numpy()[at], "o", ms=3.5, mfc="none", color="tab:green", label="beat onset")
        ax.plot(b.loc[ok, "sbp_s"], b.loc[ok, "sbp_mmHg"], "v", ms=4, color="black", label="SBP")
        ax.plot(b.loc[ok, "dbp_s"], b.loc[ok, "dbp_mmHg"], "^", ms=4, color="0.45", label="DBP")
        seen = set()
        for _, r in b[~ok].iterrows():
            v = r["verdict"]
            ax.axvspan(max(t0, r["onset_s"]), min(t1, r["end_s"]), color=_verdict_colour(v), alpha=0.25, lw=0,
                       label=None if v in seen else f"rejected: {v}")
            seen.add(v)
        ax.set_title(f"{len(b)} beats in the window: {_beat_counts(b)}" if len(b) else "no beat in the window",
                     fontsize=9)
    ax.set_xlim(t0, t1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{rec.channels.loc[k, 'name']} ({rec.channels.loc[k, 'units']})")
    headroom(ax, 0.22)
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    fig.suptitle(_record_title(rec, k) + f" — {t0:g} to {t1:g} s", fontsize=10)
    fig.tight_layout()
    return name, fig


def record_pages(rec, window=None, page_s=60.0, max_pages=None):
    """The pressure channel over time with beat onsets, the SBP / DBP marks of the accepted beats
    and each rejected beat shaded in its reason's colour: one figure for window=(t0, t1) s, else
    pages of page_s s over the whole recording (the first max_pages of them when given)."""
    k = record_channel(rec)
    if window is not None:
        t0, t1 = float(window[0]), float(window[1])
        return [_record_window(rec, k, t0, t1, f"record_window_{safe(f'{t0:g}')}-{safe(f'{t1:g}')}s.png")]
    wins = record_windows(rec, page_s)
    if max_pages is not None:
        wins = wins[:max_pages]
    return [_record_window(rec, k, t0, t1, f"record_page_{i + 1:03d}.png") for i, (t0, t1) in enumerate(wins)]


def record(rec, window=None, page_s=60.0, max_pages=None):
    """Every figure of a recording: record_overview and record_pages (or the one window)."""
    return record_overview(rec) + record_pages(rec, window, page_s, max_pages)
