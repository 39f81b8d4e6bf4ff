#!/usr/bin/python3
"""Draw PNG figures of whatever a cvsid results file (HDF5, schema "cvsid-results") holds.

Usage:
    /usr/bin/python3 scripts/plot.py F.h5 --out DIR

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

try:
    import h5py  # noqa: E402
except ImportError:  # pragma: no cover - environment problem
    sys.stderr.write("plot.py: h5py is not importable; run with /usr/bin/python3 (Debian's python3-h5py)\n")
    sys.exit(2)

SCHEMA = "cvsid-results"
SCHEMA_VERSIONS = (1,)  # the schema_version values this script knows (results/schema.hpp kVersion)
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

    # ------------------------------------------------------------------ /fit
    def fit_ids(self, n=None):
        ids = strs(self.f, "/fit/patient_id", required=False)
        g = node(self.f, "/fit/traces")
        if ids is None and g is not None and n is None:
            ids = sorted(g.keys())
        if ids is None:
            ids = [f"#{i}" for i in range(n or 0)]
        return ids

    def fig_fit_traces(self):
        g = node(self.f, "/fit/traces")
        if g is None:
            raise Skip("/fit/traces")
        order = self.fit_ids()
        ids = [i for i in order if i in g] + sorted(k for k in g.keys() if k not in order)
        if not ids:
            raise Skip("no traces")
        npages = math.ceil(len(ids) / PER_PAGE)
        for page in range(npages):
            chunk = ids[page * PER_PAGE:(page + 1) * PER_PAGE]
            nc = min(4, len(chunk))
            nr = math.ceil(len(chunk) / nc)
            fig, axs = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.2 * nr + 0.6), squeeze=False)
            for ax in axs.flat[len(chunk):]:
                ax.set_visible(False)
            for ax, pid in zip(axs.flat, chunk):
                base = f"/fit/traces/{pid}"
                t = arr(self.f, base + "/time_s", required=False)
                if t is None:
                    ax.set_title(f"{pid}: no time_s", fontsize=9)
                    continue
                for key, c, style, lab in (("sbp_data", "tab:red", "o", "SBP data"),
                                           ("dbp_data", "tab:blue", "o", "DBP data"),
                                           ("sbp_model", "darkred", "-", "SBP model"),
                                           ("dbp_model", "navy", "-", "DBP model")):
                    y = arr(self.f, f"{base}/{key}", required=False)
                    if y is None:
                        continue
                    n = min(t.size, y.size)
                    if style == "o":
                        ax.plot(t[:n], y[:n], style, color=c, ms=2.5, alpha=0.6, label=lab)
                    else:
                        ax.plot(t[:n], y[:n], style, color=c, lw=1.4, label=lab)
                ax.set_title(self.fit_patient_title(pid), fontsize=9)
                ax.set_xlabel("time (s)")
                ax.set_ylabel("pressure (mmHg)")
                ax.grid(alpha=0.3)
            h, lab = axs.flat[0].get_legend_handles_labels()
            if h:
                fig.legend(h, lab, loc="upper right", ncol=4, fontsize=8)
            self.suptitle(fig, f"Fit: model vs data per patient (page {page + 1}/{npages})")
            fig.tight_layout(rect=(0, 0, 1, 0.95))
            self.save(fig, f"fit_traces_{page + 1}.png")

    def fit_patient_title(self, pid):
        ids = strs(self.f, "/fit/patient_id", required=False)
        if ids is None or pid not in ids:
            return pid
        i = ids.index(pid)
        parts = [pid]
        age = arr(self.f, "/fit/age", required=False)
        sex = strs(self.f, "/fit/sex", required=False)
        if age is not None and i < age.size and np.isfinite(age[i]):
            parts.append(f"{age[i]:.0f} y")
        if sex is not None and i < len(sex):
            parts.append(sex[i])
        rmse = arr(self.f, "/fit/rmse_mmHg", required=False)
        if rmse is not None and i < rmse.size and np.isfinite(rmse[i]):
            parts.append(f"RMSE {rmse[i]:.1f} mmHg")
        return ", ".join(parts)

    def fit_table(self):
        names = strs(self.f, "/fit/param_names")
        est = np.atleast_2d(arr(self.f, "/fit/estimate"))
        if est.shape[1] != len(names) and est.shape[0] == len(names):
            est = est.T
        lo = arr(self.f, "/fit/ci95_low", required=False)
        hi = arr(self.f, "/fit/ci95_high", required=False)
        lo = None if lo is None else np.atleast_2d(lo).reshape(est.shape)
        hi = None if hi is None else np.atleast_2d(hi).reshape(est.shape)
        st = arr(self.f, "/fit/status", required=False)
        st = np.zeros(est.shape[0]) if st is None or st.size != est.shape[0] else st.reshape(-1)
        if not np.isfinite(est).any():  # e.g. OUT.part of a run that has committed no patient yet
            raise Skip("no estimate")
        return names, est, lo, hi, st

    @staticmethod
    def yerr(est, lo, hi, j, idx=slice(None)):
        if lo is None or hi is None:
            return None
        e = est[idx, j]
        err = np.vstack([np.clip(e - lo[idx, j], 0, None), np.clip(hi[idx, j] - e, 0, None)])
        return np.nan_to_num(err, nan=0.0, posinf=0.0)  # NaN bound (not identifiable): no bar

    def fig_fit_estimates(self):
        names, est, lo, hi, st = self.fit_table()
        ids = self.fit_ids(est.shape[0])
        n = est.shape[0]
        x = np.arange(n)
        P = len(names)
        fig, axs = plt.subplots(P, 1, figsize=(max(7, min(18, 0.35 * n + 3)), 2.8 * P + 0.8),
                                sharex=True, squeeze=False)
        status_style = {0: ("tab:blue", "converged"), 1: ("tab:orange", "not converged"), 2: ("tab:red", "failed")}
        for j, (ax, pname) in enumerate(zip(axs[:, 0], names)):
            for code, (c, lab) in status_style.items():
                m = (st == code) & np.isfinite(est[:, j])
                if not m.any():
                    continue
                ax.errorbar(x[m], est[m, j], yerr=self.yerr(est, lo, hi, j, m), fmt="o", ms=4,
                            color=c, ecolor=c, elinewidth=1, capsize=2,
                            label=lab + (" (95% CI)" if lo is not None else ""))
            m = ~np.isin(st, list(status_style)) & np.isfinite(est[:, j])
            if m.any():
                ax.errorbar(x[m], est[m, j], fmt="s", color="gray", label="other status")
            ax.set_ylabel(pname + (f" ({unit(pname)})" if unit(pname) else ""))
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axs[-1, 0].set_xlabel("patient")
        if n <= 40:
            axs[-1, 0].set_xticks(x)
            axs[-1, 0].set_xticklabels(ids[:n], rotation=60, ha="right", fontsize=7)
        self.suptitle(fig, "Fit: estimates per patient with 95% confidence intervals")
        fig.tight_layout()
        self.save(fig, "fit_estimates.png")

    def fig_fit_vs_age(self):
        names, est, lo, hi, st = self.fit_table()
        age = arr(self.f, "/fit/age").reshape(-1)
        sex = strs(self.f, "/fit/sex")
        if age.size != est.shape[0] or len(sex) != est.shape[0]:
            raise ValueError(f"/fit/age ({age.size}) and /fit/sex ({len(sex)}) do not match "
                             f"/fit/estimate rows ({est.shape[0]})")
        sex = np.array([s.strip().upper()[:1] if s.strip() else "?" for s in sex])
        for j, pname in enumerate(names):
            fig, ax = plt.subplots(figsize=(7, 4.5))
            for s in sorted(set(sex), key=lambda v: (v not in SEX_COLOUR, v)):
                m = (sex == s) & (st != 2) & np.isfinite(est[:, j]) & np.isfinite(age)
                if not m.any():
                    continue
                lab = {"M": "men", "F": "women"}.get(s, f"sex {s}")
                ax.errorbar(age[m], est[m, j], yerr=self.yerr(est, lo, hi, j, m), fmt="o", ms=4,
                            color=SEX_COLOUR.get(s, "gray"), elinewidth=0.8, capsize=2, alpha=0.8,
                            label=f"{lab} (n = {int(m.sum())})")
            ax.set_xlabel("age (years)")
            ax.set_ylabel(label(pname))
            # Fits work in log space (intervals exp(theta +- 1.96 se), symmetric on a log axis).
            shown = est[(st != 2) & np.isfinite(est[:, j]), j]
            if shown.size and (shown > 0).all():
                ax.set_yscale("log")
            ax.set_title(f"Fit: {pname} vs age by sex (95% CI)")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
            fig.tight_layout()
            self.save(fig, f"fit_{safe(pname)}_vs_age.png")

    def fig_fit_profiles(self):
        g = node(self.f, "/fit/profiles")
        if g is None:
            raise Skip("/fit/profiles")
        names = strs(self.f, "/fit/param_names", required=False) or []
        est = arr(self.f, "/fit/estimate", required=False)
        for pname in sorted(g.keys()):
            base = f"/fit/profiles/{pname}"
            self.run(f"fit_profile_{pname}", self.fig_fit_profile, base, pname, names, est)

    def fig_fit_profile(self, base, pname, names, est):
        val = np.atleast_2d(arr(self.f, base + "/value"))
        chi2 = np.atleast_2d(arr(self.f, base + "/chi2"))
        thr = arr(self.f, base + "/threshold", required=False)
        n = val.shape[0]
        ids = self.fit_ids(n)
        j = names.index(pname) if pname in names else None
        npages = math.ceil(n / PER_PAGE)
        for page in range(npages):
            rows = list(range(page * PER_PAGE, min(n, (page + 1) * PER_PAGE)))
            nc = min(4, len(rows))
            nr = math.ceil(len(rows) / nc)
            fig, axs = plt.subplots(nr, nc, figsize=(4 * nc, 3.1 * nr + 0.6), squeeze=False)
            for ax in axs.flat[len(rows):]:
                ax.set_visible(False)
            for ax, i in zip(axs.flat, rows):
                ax.plot(val[i], chi2[i], "o-", ms=3, lw=1.2, color="tab:blue", label="profile χ²")
                if thr is not None:
                    th = float(thr.reshape(-1)[i if thr.size == n else 0])
                    ax.axhline(th, color="tab:red", ls="--", lw=1, label="threshold")
                if j is not None and est is not None and np.ndim(est) == 2 and i < est.shape[0]:
                    ax.axvline(est[i, j], color="gray", ls=":", lw=1, label="estimate")
                ax.set_title(ids[i] if i < len(ids) else f"#{i}", fontsize=9)
                ax.set_xlabel(pname + (f" ({unit(pname)})" if unit(pname) else ""))
                ax.set_ylabel("χ² (–)")
                ax.grid(alpha=0.3)
            h, lab = axs.flat[0].get_legend_handles_labels()
            fig.legend(h, lab, loc="upper right", ncol=3, fontsize=8)
            self.suptitle(fig, f"Fit: profile likelihood of {pname} (page {page + 1}/{npages})")
            fig.tight_layout(rect=(0, 0, 1, 0.94))
            self.save(fig, f"fit_profile_{safe(pname)}_{page + 1}.png")

    def fit_pages(self, rows):
        """Per-patient grid pages: yields (page, npages, fig, [(ax, row)])."""
        npages = math.ceil(len(rows) / PER_PAGE)
        for page in range(npages):
            chunk = rows[page * PER_PAGE:(page + 1) * PER_PAGE]
            nc = min(4, len(chunk))
            nr = math.ceil(len(chunk) / nc)
            fig, axs = plt.subplots(nr, nc, figsize=(4 * nc, 3.1 * nr + 0.6), squeeze=False)
            for ax in axs.flat[len(chunk):]:
                ax.set_visible(False)
            yield page, npages, fig, list(zip(axs.flat, chunk))

    def fig_fit_starts(self):
        """Waterfall: each patient's start costs sorted ascending; a plateau of equal lowest costs
        means the optimum was found from several starts."""
        if node(self.f, "/fit/starts") is None:
            raise Skip("/fit/starts")
        owner = arr(self.f, "/fit/starts/patient_index").reshape(-1).astype(int)
        cost = arr(self.f, "/fit/starts/cost").reshape(-1)
        status = arr(self.f, "/fit/starts/status").reshape(-1).astype(int)
        if not (owner.size == cost.size == status.size):
            raise ValueError("/fit/starts: patient_index, cost and status differ in length")
        run = status >= 0
        rows = sorted(set(owner[run].tolist()))
        if not rows:
            raise Skip("no start run")
        ids = self.fit_ids(max(rows) + 1)
        colour = {0: ("tab:blue", "converged"), 1: ("tab:orange", "not converged"), 2: ("tab:red", "failed")}
        for page, npages, fig, cells in self.fit_pages(rows):
            for ax, i in cells:
                m = run & (owner == i)
                c, st = cost[m], status[m]
                order = np.argsort(np.where(np.isfinite(c), c, np.inf), kind="stable")
                c, st = c[order], st[order]
                x = np.arange(1, c.size + 1)
                ax.plot(x, c, "-", color="gray", lw=0.8)
                for code, (col, lab) in colour.items():
                    k = st == code
                    if k.any():
                        ax.plot(x[k], c[k], "o", color=col, ms=4, label=lab)
                fin = c[np.isfinite(c)]
                if fin.size and (fin > 0).all() and fin.max() > 10 * fin.min():
                    ax.set_yscale("log")
                ax.set_title(ids[i] if i < len(ids) else f"#{i}", fontsize=9)
                ax.set_xlabel("start, sorted by cost")
                ax.set_ylabel("cost (-)")
                ax.grid(alpha=0.3)
            handles = {}
            for ax, _ in cells:
                for h, lab in zip(*ax.get_legend_handles_labels()):
                    handles.setdefault(lab, h)
            if handles:
                fig.legend(list(handles.values()), list(handles), loc="upper right", ncol=3, fontsize=8)
            self.suptitle(fig, f"Fit: multistart waterfall per patient (page {page + 1}/{npages})")
            fig.tight_layout(rect=(0, 0, 1, 0.94))
            self.save(fig, f"fit_starts_{page + 1}.png")

    def fig_fit_correlation(self):
        names = strs(self.f, "/fit/param_names")
        P = len(names)
        if P < 2:
            raise Skip("one parameter: no correlation")
        corr = arr(self.f, "/fit/correlation")
        corr = corr.reshape(-1, P, P)
        st = arr(self.f, "/fit/status", required=False)
        n = corr.shape[0]
        st = np.zeros(n) if st is None or st.size != n else st.reshape(-1)
        rows = [i for i in range(n) if st[i] >= 0 and np.isfinite(corr[i]).any()]
        if not rows:
            raise Skip("no correlation")
        ids = self.fit_ids(n)
        for page, npages, fig, cells in self.fit_pages(rows):
            im = None
            for ax, i in cells:
                im = ax.imshow(np.ma.masked_invalid(corr[i]), vmin=-1, vmax=1, cmap="RdBu_r")
                ax.set_xticks(range(P))
                ax.set_yticks(range(P))
                ax.set_xticklabels(names, rotation=60, fontsize=7)
                ax.set_yticklabels(names, fontsize=7)
                if P <= 6:
                    for a in range(P):
                        for b in range(P):
                            if np.isfinite(corr[i, a, b]):
                                ax.text(b, a, f"{corr[i, a, b]:.2f}", ha="center", va="center", fontsize=7)
                ax.set_title(ids[i] if i < len(ids) else f"#{i}", fontsize=9)
            fig.colorbar(im, ax=[ax for ax, _ in cells], shrink=0.8, label="correlation (-)")
            self.suptitle(fig, f"Fit: parameter correlation per patient (page {page + 1}/{npages})")
            self.save(fig, f"fit_correlation_{page + 1}.png")

    def fit(self):
        if node(self.f, "/fit") is None:
            return
        self.run("fit_traces", self.fig_fit_traces)
        self.run("fit_estimates", self.fig_fit_estimates)
        self.run("fit_vs_age", self.fig_fit_vs_age)
        self.run("fit_profiles", self.fig_fit_profiles)
        self.run("fit_starts", self.fig_fit_starts)
        self.run("fit_correlation", self.fig_fit_correlation)

    # ------------------------------------------------------------------ /study
    def study_io(self):
        pn = strs(self.f, "/study/param_names")
        on = strs(self.f, "/study/output_names")
        return pn, on

    def fig_study_sobol(self):
        pn, on = self.study_io()
        base = "/study/sobol"
        S1 = np.atleast_2d(arr(self.f, base + "/S1")).reshape(len(pn), len(on))
        ST = np.atleast_2d(arr(self.f, base + "/ST")).reshape(len(pn), len(on))
        c1 = arr(self.f, base + "/S1_conf", required=False)
        cT = arr(self.f, base + "/ST_conf", required=False)
        c1 = None if c1 is None else c1.reshape(S1.shape)
        cT = None if cT is None else cT.reshape(ST.shape)
        x = np.arange(len(pn))
        w = 0.38
        for q, oname in enumerate(on):
            fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(pn) + 2), 4.5))
            ax.bar(x - w / 2, S1[:, q], w, yerr=None if c1 is None else c1[:, q], capsize=3,
                   color="tab:blue", label="S1 (first order)")
            ax.bar(x + w / 2, ST[:, q], w, yerr=None if cT is None else cT[:, q], capsize=3,
                   color="tab:orange", label="ST (total)")
            ax.set_xticks(x)
            ax.set_xticklabels(pn, rotation=30 if len(pn) > 6 else 0, ha="right" if len(pn) > 6 else "center")
            ax.set_xlabel("parameter")
            ax.set_ylabel("Sobol index (–)")
            ax.axhline(0, color="black", lw=0.6)
            ax.set_title(f"Sobol indices of {oname}" + (f" ({unit(oname)})" if unit(oname) else "")
                         + (" with 95% CI" if c1 is not None or cT is not None else ""))
            ax.grid(alpha=0.3, axis="y")
            ax.legend(loc="best")
            fig.tight_layout()
            self.save(fig, f"study_sobol_{safe(oname)}.png")

    def fig_study_morris(self):
        pn, on = self.study_io()
        mu = np.atleast_2d(arr(self.f, "/study/morris/mu_star")).reshape(len(pn), len(on))
        sg = np.atleast_2d(arr(self.f, "/study/morris/sigma")).reshape(len(pn), len(on))
        for q, oname in enumerate(on):
            fig, ax = plt.subplots(figsize=(6.5, 5))
            for i, p in enumerate(pn):
                ax.scatter(mu[i, q], sg[i, q], s=40, color=f"C{i % 10}", label=p, zorder=3)
                ax.annotate(p, (mu[i, q], sg[i, q]), textcoords="offset points", xytext=(4, 4), fontsize=8)
            lim = np.nanmax(np.r_[mu[:, q], sg[:, q], 0.0])
            if np.isfinite(lim) and lim > 0:
                ax.plot([0, lim], [0, lim], color="gray", ls=":", lw=1, label="σ = μ*")
            u = unit(oname)
            ax.set_xlabel(f"μ* (mean |elementary effect|){' (' + u + ')' if u else ''}")
            ax.set_ylabel(f"σ (std of elementary effects){' (' + u + ')' if u else ''}")
            ax.set_title(f"Morris screening of {oname}")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8, ncol=2)
            fig.tight_layout()
            self.save(fig, f"study_morris_{safe(oname)}.png")

    def study_samples(self):
        pn, on = self.study_io()
        X = np.atleast_2d(arr(self.f, "/study/samples"))
        Y = np.atleast_2d(arr(self.f, "/study/outputs"))
        if X.shape[1] != len(pn):
            X = X.reshape(-1, len(pn))
        if Y.shape[1] != len(on):
            Y = Y.reshape(-1, len(on))
        m = min(X.shape[0], Y.shape[0])  # a killed run may leave tables of different lengths
        X, Y = X[:m], Y[:m]
        st = arr(self.f, "/study/status", required=False)
        ok = np.ones(m, bool) if st is None or st.size < m else st.reshape(-1)[:m] == 0
        return pn, on, X, Y, ok

    def fig_study_age(self):
        pn, on = self.study_io()
        age = arr(self.f, "/study/covariates/age", required=False)
        sex = None
        if node(self.f, "/study/covariates/sex") is not None:
            sex = strs(self.f, "/study/covariates/sex")
        Y = np.atleast_2d(arr(self.f, "/study/outputs")).reshape(-1, len(on))
        if age is None or sex is None:
            X = np.atleast_2d(arr(self.f, "/study/samples")).reshape(-1, len(pn))
            if age is None and "age" in pn:
                age = X[:, pn.index("age")]
            if sex is None and "sex" in pn:
                sex = [f"{v:g}" for v in X[:, pn.index("sex")]]
        if age is None:
            raise Skip("age")
        age = age.reshape(-1)
        m = min(age.size, Y.shape[0], len(sex) if sex is not None else Y.shape[0])
        age, Y = age[:m], Y[:m]
        sex = None if sex is None else sex[:m]
        st = arr(self.f, "/study/status", required=False)
        ok = np.ones(m, bool) if st is None or st.size < m else st.reshape(-1)[:m] == 0
        groups = np.array(["all"] * Y.shape[0]) if sex is None else np.array(
            [s.strip().upper()[:1] if s.strip() and not s[0].isdigit() else s.strip() for s in sex])
        sex_name = {"M": "men", "F": "women"}
        for q, oname in enumerate(on):
            fig, ax = plt.subplots(figsize=(7, 4.5))
            for k, s in enumerate(sorted(set(groups))):
                m = ok & (groups == s)
                if not m.any():
                    continue
                c = SEX_COLOUR.get(s, ("tab:green", "tab:purple", "tab:brown", "tab:olive")[k % 4])
                lab = sex_name.get(s, f"sex = {s}" if s != "all" else "all samples")
                ax.scatter(age[m], Y[m, q], s=14, alpha=0.6, color=c, label=f"{lab} (n = {int(m.sum())})")
                a, y = age[m], Y[m, q]
                fin = np.isfinite(a) & np.isfinite(y)
                if np.unique(a[fin]).size >= 3:  # per-age mean line to show the trend
                    ua = np.unique(a[fin])
                    if ua.size <= 40:
                        ax.plot(ua, [np.mean(y[fin][a[fin] == v]) for v in ua], color=c, lw=1.5)
                    else:
                        co = np.polyfit(a[fin], y[fin], 1)
                        xs = np.linspace(a[fin].min(), a[fin].max(), 50)
                        ax.plot(xs, np.polyval(co, xs), color=c, lw=1.5)
            ax.set_xlabel("age (years)")
            ax.set_ylabel(label(oname))
            ax.set_title(f"Study: {oname} vs age by sex")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
            fig.tight_layout()
            self.save(fig, f"study_{safe(oname)}_vs_age.png")

    def fig_study_scatter(self):
        pn, on, X, Y, ok = self.study_samples()
        cols = [i for i, p in enumerate(pn) if p != "sex"][:PER_PAGE]
        if not cols:
            raise Skip("params")
        for q, oname in enumerate(on):
            nc = min(4, len(cols))
            nr = math.ceil(len(cols) / nc)
            fig, axs = plt.subplots(nr, nc, figsize=(3.6 * nc, 3.0 * nr + 0.6), squeeze=False, sharey=True)
            for ax in axs.flat[len(cols):]:
                ax.set_visible(False)
            for ax, i in zip(axs.flat, cols):
                ax.scatter(X[ok, i], Y[ok, q], s=8, alpha=0.5, color="tab:blue",
                           label=f"{int(ok.sum())} samples")
                if (~ok).any():
                    ax.scatter(X[~ok, i], np.full((~ok).sum(), np.nanmin(Y[ok, q]) if ok.any() else 0),
                               s=12, marker="x", color="tab:red", label="failed")
                ax.set_xlabel(pn[i] + (f" ({unit(pn[i])})" if unit(pn[i]) else ""))
                ax.grid(alpha=0.3)
            for r in range(nr):
                axs[r, 0].set_ylabel(label(oname))
            axs.flat[0].legend(loc="best", fontsize=7)
            self.suptitle(fig, f"Study: {oname} against each parameter")
            fig.tight_layout(rect=(0, 0, 1, 0.95))
            self.save(fig, f"study_scatter_{safe(oname)}.png")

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
        G, M = G[:rows], M[:rows]
        stable = arr(self.f, "/tune/stable", required=False)
        unstable = (stable.reshape(-1)[:rows] == 0) if stable is not None and stable.size >= rows \
            else np.zeros(rows, bool)
        xi = pn.index("alpha") if "alpha" in pn else 0
        xname = pn[xi]
        others = [i for i in range(len(pn)) if i != xi]
        combos = np.unique(G[:, others], axis=0) if others else np.zeros((1, 0))
        if len(combos) > 8:  # too many series: colour by the first other parameter instead
            combos = None
        aopt = self.tune_alpha()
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
                ax.plot(G[unstable, xi], M[unstable, q], "x", color="tab:red", ms=7, mew=1.5,
                        label="unstable closed loop")
            if aopt is not None and xname == "alpha":
                ax.axvline(aopt, color="gray", ls="--", lw=1, label=f"chosen alpha = {aopt:g}")
            ax.set_xlabel(xname + (f" ({unit(xname)})" if unit(xname) else " (–)"))
            ax.set_ylabel(label(mname) if unit(mname) else mname)
            ax.set_title(mname, fontsize=10)
            if np.all(G[:, xi] > 0) and np.nanmax(G[:, xi]) / max(np.nanmin(G[:, xi]), 1e-300) > 50:
                ax.set_xscale("log")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
        self.suptitle(fig, f"Controller tuning: metrics vs {xname}")
        fig.tight_layout(rect=(0, 0, 1, 0.95))
        self.save(fig, "tune_metrics.png")

    def fig_tune_optimum(self):
        base = "/tune/optimum"
        t = arr(self.f, base + "/time_s")
        pref = arr(self.f, base + "/p_ref")
        psa = arr(self.f, base + "/p_sa")
        u = arr(self.f, base + "/u")
        a = self.tune_alpha()
        fig, axs = plt.subplots(2, 1, figsize=(9, 6.4), sharex=True)
        series(axs[0], t, pref, color="black", lw=1.3, label="p_ref (reference)")
        series(axs[0], t, psa, color="tab:red", ls="--", lw=1.3, label="p_sa (systemic arteries)")
        axs[0].set_ylabel("pressure (mmHg)")
        axs[0].set_title("(a) tracking", fontsize=10)
        series(axs[1], t, u, color="tab:blue", lw=1.2, label="u (LV actuator pressure)")
        axs[1].set_ylabel("u (mmHg)")
        axs[1].set_title("(b) actuator", fontsize=10)
        axs[1].set_xlabel("time (s)")
        for ax in axs:
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        self.suptitle(fig, "Controller tuning: tracking at the chosen alpha"
                      + (f" = {a:g}" if a is not None else ""))
        fig.tight_layout()
        self.save(fig, "tune_optimum_tracking.png")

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
        p.study()
        p.tune()
    if p.failed:
        sys.stderr.write(f"plot.py: {a.file}: {len(p.failed)} figure(s) failed: {', '.join(p.failed)}\n")
        return 1
    if not p.written:
        sys.stderr.write(f"plot.py: {a.file}: nothing to plot (no /simulation, /batch, /fit, /study or /tune data)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
