"""Draw PNG figures of whatever a cvsid results file (HDF5, schema "cvsid-results") holds:
the command behind `cvsid plot` (through scripts/plot.py).

Usage:
    /usr/bin/python3 -m cvsid.plot F.h5 --out DIR

Prints the path of every PNG written, one per line, on stdout. Warnings (a figure skipped
because its data are malformed) go to stderr. Exit codes: 0 success (also when F.h5 holds
nothing plottable), 1 some figure failed, 2 F.h5 missing, unreadable or not a cvsid results
file (root attribute schema != "cvsid-results"), or bad arguments.

Sections (each figure is skipped silently when its datasets are absent):
  /simulation   model A "open-loop"   fig_3_6_ventricular_inputs, fig_3_7_systemic_pulmonary,
                                      fig_sim_full_run
                model B "baroreflex"  fig_4_9_baroreflex, fig_baroreflex_signals
                model C "controller"  fig_4_12_controller
                model D "closed-loop" fig_closed_loop, fig_closed_loop_last_beats
                any model             fig_sim_beatwise_bp (sbp_/dbp_/map_<site> readings),
                                      fig_sim_observables (unknown model)
  /batch        batch_bp_traces, batch_hist_final
  /fit          fit_traces_<page>, fit_estimates, fit_<param>_vs_age, fit_profile_<param>_<page>,
                fit_starts_<page> (waterfall of /fit/starts), fit_correlation_<page> (P >= 2);
                a run's OUT.part is drawn too: patients not committed yet (status -1) are left out
  /study        study_sobol_<output>, study_morris_<output>, study_<output>_vs_age,
                study_scatter_<output>
  /tune         tune_metrics, tune_optimum_tracking
"""
import argparse
import math
import os
import re
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

try:
    import h5py  # noqa: E402
except ImportError:  # pragma: no cover - environment problem
    sys.stderr.write("plot.py: h5py is not importable; run with /usr/bin/python3 (Debian's python3-h5py)\n")
    sys.exit(2)

SCHEMA = "cvsid-results"
SCHEMA_VERSIONS = (1,)  # the schema_version values this script knows (results/schema.hpp kVersion)
from . import plots  # noqa: E402
from .readers import (fit_correlation_frame, fit_frame, fit_profiles_frame, fit_starts_frame,  # noqa: E402
                      fit_traces_frame, study_frame, study_indices_frame)
from .plots import DPI, SITE_LABEL, UNIT_OVERRIDE, headroom, label, series, unit  # noqa: E402


# ----------------------------------------------------------------------------- helpers
class Skip(Exception):
    """A figure's data are absent: skip it without a warning."""


def decode(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.shape == ():
        return decode(v[()])
    if isinstance(v, np.generic):
        return v.item()
    return v


def attr(obj, name, default=None):
    if obj is None or name not in obj.attrs:
        return default
    v = decode(obj.attrs[name])
    if isinstance(v, np.ndarray) and v.size == 1:
        v = decode(v.reshape(-1)[0])
    return v


def node(f, path):
    """The group or dataset at path, or None."""
    try:
        return f[path] if path in f else None
    except (KeyError, ValueError):
        return None


def arr(f, path, required=True):
    """Float array at path; raises Skip when absent and required, else returns None."""
    d = node(f, path)
    if d is None or not isinstance(d, h5py.Dataset):
        if required:
            raise Skip(path)
        return None
    return np.asarray(d[()], dtype=float)


def strs(f, path, required=True):
    """List of str at path (vlen or fixed-length strings, or numbers)."""
    d = node(f, path)
    if d is None or not isinstance(d, h5py.Dataset):
        if required:
            raise Skip(path)
        return None
    try:
        v = d.asstr()[()]
    except (TypeError, ValueError):
        v = d[()]
    v = np.atleast_1d(v)
    return [str(decode(x)) for x in v.reshape(-1)]



def load_unit_attrs(f):
    """Read optional "units" attributes (one per name) of the name lists and their data."""
    pairs = [("/study/param_names", "/study/samples"), ("/study/output_names", "/study/outputs"),
             ("/tune/param_names", "/tune/grid"), ("/tune/metric_names", "/tune/metrics"),
             ("/fit/param_names", "/fit/estimate")]
    for names_path, data_path in pairs:
        d = node(f, names_path)
        if d is None:
            continue
        for p in (names_path, data_path):
            g = node(f, p)
            if g is None or "units" not in g.attrs:
                continue
            u = np.atleast_1d(g.attrs["units"])
            names = strs(f, names_path, required=False) or []
            if len(u) == len(names):
                UNIT_OVERRIDE.update({n: str(decode(v)) for n, v in zip(names, u) if str(decode(v))})
            break



class Plotter:
    def __init__(self, f, out, src):
        self.f = f
        self.out = out
        self.src = src
        self.written = []
        self.failed = []

    def save(self, fig, name):
        path = os.path.join(self.out, name)
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        self.written.append(path)
        print(path, flush=True)

    def run(self, name, fn, *args):
        try:
            fn(*args)
        except Skip:
            plt.close("all")
        except Exception as e:  # keep going: one bad figure must not cost the others
            plt.close("all")
            self.failed.append(name)
            sys.stderr.write(f"plot.py: warning: {self.src}: figure {name} skipped: "
                             f"{type(e).__name__}: {e}\n")

    def suptitle(self, fig, text):
        fig.suptitle(text, fontsize=12)

    # ------------------------------------------------------------------ /simulation
    def obs(self, name, required=True):
        return arr(self.f, f"/simulation/observables/{name}", required)

    def has_obs(self, name):
        return node(self.f, f"/simulation/observables/{name}") is not None

    def sim_model(self):
        g = node(self.f, "/simulation")
        m = attr(g, "model") or attr(self.f, "model")
        if m:
            return str(m)
        # no attribute: infer from what is stored
        if self.has_obs("p_ref") or self.has_obs("u"):
            return "controller"
        if self.has_obs("p_lv") and (self.has_obs("emax") or self.has_obs("hr")):
            return "closed-loop"
        if self.has_obs("p_lv"):
            return "open-loop"
        if self.has_obs("emax") or self.has_obs("b_prime"):
            return "baroreflex"
        return "unknown"

    def sim_tag(self):
        g = node(self.f, "/simulation")
        tag = ""
        for k in ("protocol", "label", "name", "inputs"):
            v = attr(g, k)
            if v:
                tag = f" — {os.path.basename(str(v))}"
                break
        st = attr(g, "status")
        if isinstance(st, (int, float)) and st != 0:
            tag += f"\n[run failed, status {int(st)}: {attr(g, 'message', '')}]"
        return tag

    def last_beats_window(self, t, nbeats=3):
        """(t0, t1) spanning the last nbeats beats, found from p_lv onsets (or HR)."""
        t = np.asarray(t, float)
        plv = self.obs("p_lv", required=False)
        if plv is not None and plv.size == t.size and np.ptp(plv[np.isfinite(plv)]) > 0:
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
        hr = self.obs("hr", required=False)
        period = 60.0 / float(hr[-1]) if hr is not None and hr.size and hr[-1] > 0 else 0.75
        return max(t[0], t[-1] - nbeats * period), t[-1]

    def window(self, t, names, nbeats=3):
        t0, t1 = self.last_beats_window(t, nbeats)
        m = (t >= t0) & (t <= t1)
        out = {}
        for n in names:
            y = self.obs(n, required=False)
            if y is not None and y.size == t.size:
                out[n] = y[m]
        return t[m], out

    def fig_3_6(self):
        t = arr(self.f, "/simulation/time_s")
        tw, d = self.window(t, ["p_lv", "p_rv"])
        if not d:
            raise Skip("p_lv/p_rv")
        fig, ax = plt.subplots(figsize=(8, 4.5))
        styles = {"p_lv": dict(color="tab:red", label="p_lv (left ventricle)"),
                  "p_rv": dict(color="tab:blue", label="p_rv (right ventricle)")}
        for n, y in d.items():
            ax.plot(tw, y, lw=1.4, **styles[n])
        ax.set_xlabel("time (s)")
        ax.set_ylabel("pressure (mmHg)")
        ax.set_title("Ventricular pressure inputs, last beats (cf. thesis Fig 3.6)" + self.sim_tag())
        ax.grid(alpha=0.3)
        headroom(ax, 0.2)
        ax.legend(loc="upper center", ncol=2)
        fig.tight_layout()
        self.save(fig, "fig_3_6_ventricular_inputs.png")

    def fig_3_7(self):
        t = arr(self.f, "/simulation/time_s")
        sysn = ["p_lv", "p_ao", "p_sa", "p_sv"]
        puln = ["p_rv", "p_pa", "p_par", "p_pv"]
        tw, d = self.window(t, sysn + puln)
        if not any(n in d for n in sysn + puln):
            raise Skip("pressures")
        fig, axs = plt.subplots(2, 1, figsize=(8, 8), sharex=True)
        for ax, names, title in ((axs[0], sysn, "(a) systemic circulation"),
                                 (axs[1], puln, "(b) pulmonary circulation")):
            for n in names:
                if n in d:
                    site = n[2:]
                    ls = "--" if site in ("lv", "rv") else "-"
                    ax.plot(tw, d[n], ls, lw=1.3, label=f"{n} ({SITE_LABEL.get(site, site)})")
            ax.set_ylabel("pressure (mmHg)")
            ax.set_title(title)
            ax.grid(alpha=0.3)
            headroom(ax)
            ax.legend(loc="upper center", ncol=2, fontsize=8)
        axs[1].set_xlabel("time (s)")
        self.suptitle(fig, "Systemic and pulmonary pressures, last beats (cf. thesis Fig 3.7)" + self.sim_tag())
        fig.tight_layout()
        self.save(fig, "fig_3_7_systemic_pulmonary.png")

    def fig_sim_full_run(self):
        t = arr(self.f, "/simulation/time_s")
        names = [n for n in ("p_ao", "p_sa", "p_sv", "p_pa") if self.has_obs(n)]
        if not names:
            raise Skip("pressures")
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for n in names:
            series(ax, t, self.obs(n), lw=0.7, label=f"{n} ({SITE_LABEL[n[2:]]})")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("pressure (mmHg)")
        ax.set_title("Pressures over the whole run (settling from the initial state)" + self.sim_tag())
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        self.save(fig, "fig_sim_full_run.png")

    def reading_series(self, prefix):
        g = node(self.f, "/simulation/observables")
        if g is None:
            return []
        return sorted(k for k in g.keys() if k.startswith(prefix))

    def fig_beatwise(self):
        rt = arr(self.f, "/simulation/reading_time_s")
        names = [n for p in ("sbp_", "dbp_", "map_") for n in self.reading_series(p)]
        if not names:
            raise Skip("readings")
        fig, ax = plt.subplots(figsize=(9, 4.5))
        colours = {}
        for n in names:
            y = self.obs(n)
            site = n.split("_", 1)[1]
            c = colours.setdefault(site, f"C{len(colours)}")
            ls = {"sbp": "-", "dbp": "--", "map": ":"}[n.split("_")[0]]
            mk = "o" if y.size <= 60 else None
            ax.plot(rt[: y.size], y[: rt.size], ls, color=c, marker=mk, ms=3, lw=1.2,
                    label=f"{n} ({SITE_LABEL.get(site, site)})")
        ax.set_xlabel("reading time (s)")
        ax.set_ylabel("pressure (mmHg)")
        ax.set_title("Beat-wise systolic / diastolic / mean pressure" + self.sim_tag())
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        self.save(fig, "fig_sim_beatwise_bp.png")

    def panels(self, t, specs, fname, title, figsize=None, hook=None):
        """specs: list of (list of (name, style-kwargs), ylabel, panel title)."""
        specs = [s for s in specs if any(self.has_obs(n) for n, _ in s[0])]
        if not specs:
            raise Skip(fname)
        fig, axs = plt.subplots(len(specs), 1, figsize=figsize or (9, 2.8 * len(specs) + 0.8),
                                sharex=True, squeeze=False)
        for ax, (lines, ylabel, ptitle) in zip(axs[:, 0], specs):
            for n, kw in lines:
                y = self.obs(n, required=False)
                if y is None:
                    continue
                series(ax, t, y, **{"label": n, "lw": 1.2, **kw})
            ax.set_ylabel(ylabel)
            ax.set_title(ptitle, fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axs[-1, 0].set_xlabel("time (s)")
        if hook is not None:
            hook(axs[:, 0])
        self.suptitle(fig, title + self.sim_tag())
        fig.tight_layout()
        self.save(fig, fname)

    def value_range(self, name, fmt):
        y = self.obs(name, required=False)
        if y is None or not np.isfinite(y).any():
            return ""
        return f", range {fmt % np.nanmin(y)}–{fmt % np.nanmax(y)}"

    def fig_baroreflex(self):
        t = arr(self.f, "/simulation/time_s")
        self.panels(t, [
            ([("map", dict(color="tab:purple", label="MAP"))], "MAP (mmHg)",
             "(a) mean arterial pressure (input)" + self.value_range("map", "%.1f") + " mmHg"),
            ([("emax", dict(color="tab:red", label="Emax"))], "Emax (mmHg/ml)",
             "(b) LV contractility Emax" + self.value_range("emax", "%.3f") + " mmHg/ml"),
            ([("esp", dict(color="tab:green", label="ESP = Emax · 50 ml"))], "ESP (mmHg)",
             "(c) end-systolic pressure" + self.value_range("esp", "%.1f") + " mmHg"),
        ], "fig_4_9_baroreflex.png", "Forward baroreflex response (cf. thesis Fig 4.9–4.11)")

    def fig_baroreflex_signals(self):
        t = arr(self.f, "/simulation/time_s")
        self.panels(t, [
            ([("b_prime", dict(label="B' (S-curve output)"))], "B' (–)", "(a) baroreceptor S-curve"),
            ([("b_b", dict(label="B_b (baroreceptor output)", color="tab:orange"))], "B_b (–)", "(b) baroreceptor"),
            ([("s", dict(label="S (sympathetic activity)", color="tab:brown"))], "S (–)", "(c) sympathetic activity"),
        ], "fig_baroreflex_signals.png", "Baroreflex internal signals")

    def fig_controller(self):
        t = arr(self.f, "/simulation/time_s")
        alpha = attr(node(self.f, "/simulation"), "alpha")
        tag = f" (alpha = {alpha:g})" if isinstance(alpha, (int, float)) else ""
        self.panels(t, [
            ([("p_ref", dict(color="black", ls="-", label="p_ref (reference)")),
              ("p_sa", dict(color="tab:red", ls="--", label="p_sa (systemic arteries)"))],
             "pressure (mmHg)", "(a) reference and arterial pressure"),
            ([("u", dict(color="tab:blue", label="u (LV actuator pressure)"))], "u (mmHg)", "(b) actuator"),
        ], "fig_4_12_controller.png", "Overwhelming controller tracking (cf. thesis Fig 4.12)" + tag)

    def fig_closed_loop(self):
        t = arr(self.f, "/simulation/time_s")
        specs = [
            ([("p_ao", dict(color="tab:red", lw=0.6, label="p_ao (aorta)")),
              ("p_sa", dict(color="tab:orange", lw=0.6, label="p_sa (systemic arteries)"))],
             "pressure (mmHg)", "(a) arterial pressures"),
            ([("emax", dict(color="tab:purple", label="Emax"))], "Emax (mmHg/ml)", "(b) LV contractility"),
            ([("hr", dict(color="tab:green", label="HR"))], "HR (bpm)", "(c) heart rate"),
        ]
        for w in ("workload", "w"):
            if self.has_obs(w):
                specs.append(([(w, dict(color="tab:gray", label="workload"))], "workload (–)", "(d) workload"))
                break
        self.panels(t, specs, "fig_closed_loop.png", "Closed loop (model D) over the protocol",
                    hook=self.overlay_readings)

    def overlay_readings(self, axs):
        """Beat-wise sbp_ao/dbp_ao readings as markers on the pressure panel, if stored."""
        rt = arr(self.f, "/simulation/reading_time_s", required=False)
        if rt is None:
            return
        for n, mk, c in (("sbp_ao", "v", "black"), ("dbp_ao", "^", "dimgray")):
            y = self.obs(n, required=False)
            if y is not None:
                m = min(rt.size, y.size)
                axs[0].plot(rt[:m], y[:m], mk, color=c, ms=3.5, ls="none", label=f"{n} (beat-wise reading)")
        axs[0].legend(loc="best", fontsize=8)

    def fig_closed_loop_last(self):
        t = arr(self.f, "/simulation/time_s")
        names = ["p_lv", "p_ao", "p_sa", "p_rv", "p_pa"]
        tw, d = self.window(t, names)
        if not d:
            raise Skip("pressures")
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for n in names:
            if n in d:
                ax.plot(tw, d[n], "--" if n in ("p_lv", "p_rv") else "-", lw=1.2,
                        label=f"{n} ({SITE_LABEL[n[2:]]})")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("pressure (mmHg)")
        ax.set_title("Closed loop: pressures over the last beats" + self.sim_tag())
        ax.grid(alpha=0.3)
        headroom(ax)
        ax.legend(loc="upper center", ncol=3, fontsize=8)
        fig.tight_layout()
        self.save(fig, "fig_closed_loop_last_beats.png")

    def fig_generic_sim(self):
        t = arr(self.f, "/simulation/time_s")
        g = node(self.f, "/simulation/observables")
        if g is None:
            raise Skip("observables")
        names = [k for k in sorted(g.keys()) if isinstance(g[k], h5py.Dataset) and g[k].shape == t.shape]
        if not names:
            raise Skip("observables")
        groups = {}
        for n in names:
            groups.setdefault(unit(n) or "value", []).append(n)
        specs = [([(n, {}) for n in ns], f"({u})" if u != "value" else "value", u) for u, ns in groups.items()]
        self.panels(t, specs[:6], "fig_sim_observables.png",
                    f"Simulation observables (model {self.sim_model()!r})")

    def simulation(self):
        if node(self.f, "/simulation") is None:
            return
        model = self.sim_model()
        if model == "open-loop":
            self.run("fig_3_6", self.fig_3_6)
            self.run("fig_3_7", self.fig_3_7)
            self.run("fig_sim_full_run", self.fig_sim_full_run)
        elif model == "baroreflex":
            self.run("fig_4_9", self.fig_baroreflex)
            self.run("fig_baroreflex_signals", self.fig_baroreflex_signals)
        elif model == "controller":
            self.run("fig_4_12", self.fig_controller)
        elif model == "closed-loop":
            self.run("fig_closed_loop", self.fig_closed_loop)
            self.run("fig_closed_loop_last_beats", self.fig_closed_loop_last)
        else:
            self.run("fig_sim_observables", self.fig_generic_sim)
        self.run("fig_sim_beatwise_bp", self.fig_beatwise)

    # ------------------------------------------------------------------ /batch
    def batch_names(self):
        g = node(self.f, "/batch/observables")
        if g is None:
            raise Skip("/batch/observables")
        return sorted(k for k in g.keys() if isinstance(g[k], h5py.Dataset))

    def batch_ok_rows(self, n):
        st = arr(self.f, "/batch/status", required=False)
        if st is None or st.size != n:
            return np.ones(n, bool)
        return st.reshape(-1) == 0

    def fig_batch_traces(self):
        allnames = self.batch_names()
        rt = arr(self.f, "/batch/reading_time_s")
        bp = [n for n in allnames if re.match(r"^(sbp|dbp|map)_", n)]
        if bp:  # one panel per site, SBP/DBP/MAP in it
            sites = sorted({n.split("_", 1)[1] for n in bp})
            panels = [(SITE_LABEL.get(s, s), "pressure (mmHg)", [n for n in bp if n.split("_", 1)[1] == s])
                      for s in sites]
        else:  # other observables: one panel each
            panels = [(n, label(n), [n]) for n in allnames[:6]]
        if not panels:
            raise Skip("no observables")
        fig, axs = plt.subplots(len(panels), 1, figsize=(9, 3.6 * len(panels) + 0.6),
                                squeeze=False, sharex=True)
        for ax, (ptitle, ylab, names) in zip(axs[:, 0], panels):
            for k, n in enumerate(names):
                y = np.atleast_2d(arr(self.f, f"/batch/observables/{n}"))
                ok = self.batch_ok_rows(y.shape[0])
                c = f"C{k}"
                for i in np.nonzero(ok)[0][:200]:  # at most 200 thin lines
                    ti = rt.reshape(-1) if rt.ndim == 1 else rt[min(i, rt.shape[0] - 1)]
                    m = min(ti.size, y.shape[1])
                    ax.plot(ti[:m], y[i, :m], color=c, lw=0.6, alpha=0.3)
                if ok.any():
                    ti = rt.reshape(-1) if rt.ndim == 1 else np.nanmedian(rt, axis=0)
                    med = np.nanmedian(y[ok], axis=0)
                    m = min(ti.size, med.size)
                    ax.plot(ti[:m], med[:m], color=c, lw=2.0,
                            label=f"{n}: median of {int(ok.sum())} instances")
            ax.set_ylabel(ylab)
            ax.set_title(ptitle, fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axs[-1, 0].set_xlabel("reading time (s)")
        self.suptitle(fig, "Batch: per-instance beat-wise readings (thin) and median (thick)")
        fig.tight_layout()
        self.save(fig, "batch_bp_traces.png")

    def fig_batch_hist(self):
        names = self.batch_names()
        if not names:
            raise Skip("names")
        names = names[:12]
        nc = min(3, len(names))
        nr = math.ceil(len(names) / nc)
        fig, axs = plt.subplots(nr, nc, figsize=(4 * nc, 3.3 * nr), squeeze=False)
        for ax in axs.flat[len(names):]:
            ax.set_visible(False)
        for ax, n in zip(axs.flat, names):
            y = np.atleast_2d(arr(self.f, f"/batch/observables/{n}"))
            ok = self.batch_ok_rows(y.shape[0])
            v = y[ok, -1]
            v = v[np.isfinite(v)]
            ax.hist(v, bins=max(5, min(40, int(np.sqrt(max(v.size, 1))) * 2)), color="tab:blue",
                    alpha=0.75, edgecolor="white", label=f"n = {v.size}")
            ax.set_xlabel(label(n))
            ax.set_ylabel("instances")
            ax.set_title(f"{n} at the last reading", fontsize=10)
            ax.legend(loc="best", fontsize=8)
        self.suptitle(fig, "Batch: distribution over instances")
        fig.tight_layout()
        self.save(fig, "batch_hist_final.png")

    def batch(self):
        if node(self.f, "/batch") is None:
            return
        self.run("batch_bp_traces", self.fig_batch_traces)
        self.run("batch_hist_final", self.fig_batch_hist)

    # ------------------------------------------------------------------ /fit, /study, /tune
    # The figures are cvsid.plots' functions of the readers' frames. The frames are built here
    # from whatever the file holds (an unfinished OUT.part, an older or partial writer), where
    # the strict readers (cvsid.readers) would refuse a missing dataset.
    def draw(self, figures):
        for name, fig in figures:
            self.save(fig, name)

    def fit_ids(self, n):
        ids = strs(self.f, "/fit/patient_id", required=False)
        return ids if ids is not None and len(ids) == n else [f"#{i}" for i in range(n)]

    def fit_table(self):
        names = strs(self.f, "/fit/param_names")
        est = np.atleast_2d(arr(self.f, "/fit/estimate"))
        if est.shape[1] != len(names) and est.shape[0] == len(names):
            est = est.T
        n = est.shape[0]

        def rows(path, shape, fill=np.nan):
            v = arr(self.f, path, required=False)
            return np.full(shape, fill) if v is None or v.size != int(np.prod(shape)) else v.reshape(shape)

        age = rows("/fit/age", (n,))
        sex = strs(self.f, "/fit/sex", required=False)
        if sex is None or len(sex) != n:
            age, sex = np.full(n, np.nan), [""] * n
        scalars = {k: rows(f"/fit/{k}", (n,)) for k in ("rmse_mmHg", "cost")}
        table = fit_frame(names, self.fit_ids(n), age, sex, rows("/fit/status", (n,), 0), [""] * n, est,
                          rows("/fit/std_error", est.shape), rows("/fit/ci95_low", est.shape),
                          rows("/fit/ci95_high", est.shape), np.nan_to_num(rows("/fit/identifiable", est.shape, 0)), scalars)
        if node(self.f, "/fit/ci95_low") is None:
            for p in names:
                del table[f"{p}_lo"], table[f"{p}_hi"]
        return table

    def fig_fit_traces(self):
        g = node(self.f, "/fit/traces")
        if g is None:
            raise Skip("/fit/traces")
        order = strs(self.f, "/fit/patient_id", required=False) or []
        ids = [i for i in order if i in g] + sorted(k for k in g.keys() if k not in order)
        traces = []
        for pid in ids:
            t = arr(self.f, f"/fit/traces/{pid}/time_s", required=False)
            if t is None:
                continue
            d = {"time_s": t}
            for k in ("sbp_data", "dbp_data", "sbp_model", "dbp_model"):
                y = arr(self.f, f"/fit/traces/{pid}/{k}", required=False)
                d[k] = np.full(t.size, np.nan) if y is None or y.size != t.size else y
            traces.append((pid, d))
        if not traces:
            raise Skip("no traces")
        try:
            table = self.fit_table()
        except Skip:
            table = None
        self.draw(plots.fit_traces(fit_traces_frame(traces), table))

    def fig_fit_estimates(self):
        self.draw(plots.fit_estimates(self.fit_table()))

    def fig_fit_vs_age(self):
        self.draw(plots.fit_vs_age(self.fit_table()))

    def fig_fit_profiles(self):
        g = node(self.f, "/fit/profiles")
        if g is None:
            raise Skip("/fit/profiles")
        table = self.fit_table()
        for pname in sorted(g.keys()):
            self.run(f"fit_profile_{pname}", self.fig_fit_profile, pname, table)

    def fig_fit_profile(self, pname, table):
        base = f"/fit/profiles/{pname}"
        val = np.atleast_2d(arr(self.f, base + "/value"))
        chi2 = np.atleast_2d(arr(self.f, base + "/chi2"))
        thr = arr(self.f, base + "/threshold", required=False)
        ids = self.fit_ids(val.shape[0])
        frame = fit_profiles_frame(ids, {pname: (val, chi2)})
        if thr is None:
            threshold = None
        elif thr.size == len(ids):
            threshold = dict(zip(ids, thr.reshape(-1))).get
        else:
            threshold = float(thr.reshape(-1)[0])
        self.draw(plots.fit_profiles(frame, table if pname in table.columns else None, threshold))

    def fig_fit_starts(self):
        if node(self.f, "/fit/starts") is None:
            raise Skip("/fit/starts")
        names = strs(self.f, "/fit/param_names")
        owner = arr(self.f, "/fit/starts/patient_index").reshape(-1).astype(int)
        cost = arr(self.f, "/fit/starts/cost").reshape(-1)
        status = arr(self.f, "/fit/starts/status").reshape(-1).astype(int)
        if not (owner.size == cost.size == status.size):
            raise ValueError("/fit/starts: patient_index, cost and status differ in length")
        if not (status >= 0).any():
            raise Skip("no start run")
        P = len(names)
        none = np.full((owner.size, P), np.nan)
        frame = fit_starts_frame(names, self.fit_ids(int(owner.max()) + 1), owner, none, none, cost,
                                 np.zeros(owner.size), status)
        self.draw(plots.fit_starts(frame))

    def fig_fit_correlation(self):
        names = strs(self.f, "/fit/param_names")
        P = len(names)
        if P < 2:
            raise Skip("one parameter: no correlation")
        corr = arr(self.f, "/fit/correlation").reshape(-1, P, P)
        st = arr(self.f, "/fit/status", required=False)
        n = corr.shape[0]
        st = np.zeros(n) if st is None or st.size != n else st.reshape(-1)
        keep = [i for i in range(n) if st[i] >= 0]
        ids = self.fit_ids(n)
        frame = fit_correlation_frame(names, [ids[i] for i in keep], corr[keep])
        figures = plots.fit_correlation(frame)
        if not figures:
            raise Skip("no correlation")
        self.draw(figures)

    def fit(self):
        if node(self.f, "/fit") is None:
            return
        self.run("fit_traces", self.fig_fit_traces)
        self.run("fit_estimates", self.fig_fit_estimates)
        self.run("fit_vs_age", self.fig_fit_vs_age)
        self.run("fit_profiles", self.fig_fit_profiles)
        self.run("fit_starts", self.fig_fit_starts)
        self.run("fit_correlation", self.fig_fit_correlation)

    # ------------------------------------------------------------------ /population
    def population(self):
        if node(self.f, "/population") is None:
            return
        from . import population, readers
        self.run("population", lambda: self.draw(population.figures(readers.read_population(self.src))))

    # ------------------------------------------------------------------ /study
    def study_indices(self, group, keys):
        pn, on = strs(self.f, "/study/param_names"), strs(self.f, "/study/output_names")
        block = {}
        for k in keys:
            v = arr(self.f, f"/study/{group}/{k}", required=k == keys[0])
            if v is not None:
                block[k] = np.atleast_2d(v).reshape(len(pn), len(on))
        return study_indices_frame(pn, on, **{group: block})

    def fig_study_sobol(self):
        self.draw(plots.study_sobol(self.study_indices("sobol", ("S1", "ST", "S1_conf", "ST_conf"))))

    def fig_study_morris(self):
        self.draw(plots.study_morris(self.study_indices("morris", ("mu_star", "sigma", "mu"))))

    def study_table(self):
        pn, on = strs(self.f, "/study/param_names"), strs(self.f, "/study/output_names")
        X = np.atleast_2d(arr(self.f, "/study/samples")).reshape(-1, len(pn))
        Y = np.atleast_2d(arr(self.f, "/study/outputs")).reshape(-1, len(on))
        m = min(X.shape[0], Y.shape[0])  # a killed run may leave tables of different lengths
        st = arr(self.f, "/study/status", required=False)
        status = np.zeros(m) if st is None or st.size < m else st.reshape(-1)[:m]
        cov = {}
        age = arr(self.f, "/study/covariates/age", required=False)
        sex = strs(self.f, "/study/covariates/sex", required=False)
        if age is not None and age.size >= m:
            cov["age"] = age.reshape(-1)[:m]
        if sex is not None and len(sex) >= m:
            cov["sex"] = sex[:m]
        return study_frame(pn, on, X[:m], Y[:m], status, cov)

    def fig_study_age(self):
        table = self.study_table()
        if "age" not in table.columns:
            raise Skip("age")
        self.draw(plots.study_vs_age(table))

    def fig_study_scatter(self):
        self.draw(plots.study_scatter(self.study_table()))

    def study(self):
        if node(self.f, "/study") is None:
            return
        self.run("study_sobol", self.fig_study_sobol)
        self.run("study_morris", self.fig_study_morris)
        self.run("study_vs_age", self.fig_study_age)
        self.run("study_scatter", self.fig_study_scatter)

    # ------------------------------------------------------------------ /tune
    def tune_alpha(self):
        g = node(self.f, "/tune/optimum")
        a = attr(g, "alpha")
        if a is None and node(self.f, "/tune/optimum/alpha") is not None:
            a = float(np.atleast_1d(arr(self.f, "/tune/optimum/alpha"))[0])
        pn = strs(self.f, "/tune/param_names", required=False) or []
        if a is None and "alpha" in pn:
            for key in ("grid", "params", "param_values"):
                v = arr(self.f, f"/tune/optimum/{key}", required=False)
                if v is not None and v.size == len(pn):
                    a = float(v.reshape(-1)[pn.index("alpha")])
                    break
        if a is None and "alpha" in pn:
            idx = arr(self.f, "/tune/optimum/index", required=False)
            grid = arr(self.f, "/tune/grid", required=False)
            if idx is None:
                idx = attr(g, "index")
            if idx is not None and grid is not None:
                i = int(np.atleast_1d(idx)[0])
                grid = grid.reshape(-1, len(pn))
                if 0 <= i < grid.shape[0]:
                    a = float(grid[i, pn.index("alpha")])
        if a is None:
            a = attr(node(self.f, "/tune"), "alpha_opt")
        return float(a) if isinstance(a, (int, float, np.integer, np.floating)) else None

    def fig_tune_metrics(self):
        pn = strs(self.f, "/tune/param_names")
        mn = strs(self.f, "/tune/metric_names")
        G = np.atleast_2d(arr(self.f, "/tune/grid")).reshape(-1, len(pn))
        M = np.atleast_2d(arr(self.f, "/tune/metrics")).reshape(-1, len(mn))
        rows = min(G.shape[0], M.shape[0])  # a killed run may leave tables of different lengths
        data = {n: G[:rows, j] for j, n in enumerate(pn)}
        data.update({n: M[:rows, j] for j, n in enumerate(mn)})
        stable = arr(self.f, "/tune/stable", required=False)
        if stable is not None and stable.size >= rows:
            data["stable"] = stable.reshape(-1)[:rows]
        table = pd.DataFrame(data)
        table.attrs["param_names"], table.attrs["metric_names"] = pn, mn
        self.draw(plots.tune_metrics(table, self.tune_alpha()))

    def fig_tune_optimum(self):
        base = "/tune/optimum"
        run = pd.DataFrame({k: arr(self.f, f"{base}/{k}") for k in ("time_s", "p_ref", "p_sa", "u")})
        self.draw(plots.tune_tracking(run, self.tune_alpha()))

    def tune(self):
        if node(self.f, "/tune") is None:
            return
        self.run("tune_metrics", self.fig_tune_metrics)
        self.run("tune_optimum_tracking", self.fig_tune_optimum)


def fail(msg):
    sys.stderr.write(f"plot.py: {msg}\n")
    sys.exit(2)


def main(argv=None):
    ap = argparse.ArgumentParser(description="PNG figures of a cvsid results file (schema cvsid-results).")
    ap.add_argument("file", help="results file F.h5")
    ap.add_argument("--out", required=True, help="directory for the PNG files (created if missing)")
    a = ap.parse_args(argv)

    if not os.path.exists(a.file):
        fail(f"{a.file}: no such file")
    if os.path.isdir(a.file):
        fail(f"{a.file}: is a directory, not a cvsid results file")
    try:
        is_h5 = h5py.is_hdf5(a.file)
    except OSError as e:
        fail(f"{a.file}: cannot read: {e}")
    if not is_h5:
        fail(f"{a.file}: not a cvsid results file (not HDF5)")
    try:
        f = h5py.File(a.file, "r")
    except OSError as e:
        fail(f"{a.file}: cannot open as HDF5: {e}")
    with f:
        schema = attr(f, "schema")
        if schema != SCHEMA:
            got = "missing" if schema is None else repr(schema)
            fail(f"{a.file}: not a cvsid results file (root attribute schema is {got}, expected {SCHEMA!r})")
        version = attr(f, "schema_version")
        if version not in SCHEMA_VERSIONS:
            fail(f"{a.file}: schema_version {version} is not supported (this script reads "
                 f"{', '.join(map(str, SCHEMA_VERSIONS))})")
        try:
            os.makedirs(a.out, exist_ok=True)
        except OSError as e:
            fail(f"{a.out}: cannot create output directory: {e}")
        load_unit_attrs(f)
        p = Plotter(f, a.out, a.file)
        p.simulation()
        p.batch()
        p.fit()
        p.population()
        p.study()
        p.tune()
    if p.failed:
        sys.stderr.write(f"plot.py: {a.file}: {len(p.failed)} figure(s) failed: {', '.join(p.failed)}\n")
        return 1
    if not p.written:
        sys.stderr.write(f"plot.py: {a.file}: nothing to plot (no /simulation, /batch, /fit, /population, /study or /tune data)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
