"""Draw PNG figures of whatever a cvsid results file (HDF5, schema "cvsid-results") holds:
the command behind `cvsid plot` (through scripts/plot.py).

Usage:
    /usr/bin/python3 -m cvsid.plot_command F.h5 --out DIR [--window T0:T1] [--page S] [--max-pages N]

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
  /record       record_overview (whole record; beat SBP/DBP, rejected beats by reason),
                record_page_<n> (pressure channel with onsets, SBP/DBP marks, rejected beats shaded
                by reason; pages of --page s, default 60, at most --max-pages, default 20) or
                record_window_<t0>-<t1>s with --window T0:T1 (s)
"""
import argparse
import os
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
from .readers import (batch_readings_frame, fit_correlation_frame, fit_frame, fit_profiles_frame,  # noqa: E402
                      fit_starts_frame, fit_traces_frame, simulation_frame, simulation_readings_frame, study_frame,
                      study_indices_frame)
from .plots import DPI, UNIT_OVERRIDE  # noqa: E402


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
    def __init__(self, f, out, src, window=None, page_s=60.0, max_pages=20):
        self.f = f
        self.out = out
        self.src = src
        self.window, self.page_s, self.max_pages = window, page_s, max_pages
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

    # ------------------------------------------------------------------ /simulation, /batch
    # The figures are cvsid.plots' functions of the readers' frames, drawn one by one so that
    # one bad figure does not cost the others.
    def simulation(self):
        g = node(self.f, "/simulation")
        if g is None or node(self.f, "/simulation/time_s") is None:
            return
        trajectory = simulation_frame(g)
        if "model" not in trajectory.attrs and attr(self.f, "model"):
            trajectory.attrs["model"] = str(attr(self.f, "model"))
        readings = simulation_readings_frame(g)
        readings.attrs = dict(trajectory.attrs)
        figures = plots.SIMULATION_FIGURES.get(plots.simulation_model(trajectory), (plots.observables,))
        for fn in figures:
            self.run(fn.__name__, lambda fn=fn: self.draw(fn(trajectory, readings) if fn is plots.closed_loop
                                                          else fn(trajectory)))
        self.run("beatwise", lambda: self.draw(plots.beatwise(readings)))

    def batch_frames(self):
        """The readings frame (instance ids '#i' where the file has none) and the status table."""
        g = node(self.f, "/batch/observables")
        if g is None:
            raise Skip("/batch/observables")
        obs = {k: np.atleast_2d(arr(self.f, f"/batch/observables/{k}")) for k in sorted(g.keys())
               if isinstance(g[k], h5py.Dataset)}
        if not obs:
            raise Skip("no observables")
        n, r = next(iter(obs.values())).shape
        ids = strs(self.f, "/batch/instance_id", required=False)
        ids = ids if ids is not None and len(ids) == n else [f"#{i}" for i in range(n)]
        rt = arr(self.f, "/batch/reading_time_s").reshape(-1)[:r]
        obs = {k: v[:, :rt.size] for k, v in obs.items() if v.shape[0] == n}
        st = arr(self.f, "/batch/status", required=False)
        table = pd.DataFrame({"instance_id": ids, "status": np.zeros(n) if st is None or st.size != n else st.reshape(-1)})
        return batch_readings_frame(ids, rt, obs), table

    def batch(self):
        if node(self.f, "/batch") is None:
            return
        frames = []
        self.run("batch", lambda: frames.extend(self.batch_frames()))
        if frames:
            self.run("batch_bp_traces", lambda: self.draw(plots.batch_traces(*frames)))
            self.run("batch_hist_final", lambda: self.draw(plots.batch_hist(*frames)))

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
        if node(self.f, "/population/diagnostics") is not None:
            self.run("population_diagnostics",
                     lambda: self.draw(population.diagnostic_figures(readers.read_population_diagnostics(self.src))))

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

    # ------------------------------------------------------------------ /record
    def record(self):
        if node(self.f, "/record") is None:
            return
        from .readers import read_signals
        rec = []
        self.run("record", lambda: rec.append(read_signals(self.src)))
        if not rec:
            return
        rec = rec[0]
        if self.window is not None:
            T = plots.record_duration(rec)
            if self.window[0] >= T:
                fail(f"{self.src}: --window {self.window[0]:g}:{self.window[1]:g} starts after the end of the "
                     f"record ({T:g} s)")
        self.run("record_overview", lambda: self.draw(plots.record_overview(rec)))
        if self.window is None:
            n = len(plots.record_windows(rec, self.page_s))
            if n > self.max_pages:
                sys.stderr.write(f"plot.py: {self.src}: record of {n} pages of {self.page_s:g} s: drew the first "
                                 f"{self.max_pages} (--max-pages N, or --window T0:T1)\n")
        self.run("record_pages", lambda: self.draw(plots.record_pages(rec, self.window, self.page_s, self.max_pages)))


def parse_window(text):
    """'T0:T1' (s, 0 <= T0 < T1) -> (T0, T1); None if malformed."""
    parts = text.split(":")
    try:
        t0, t1 = (float(p) for p in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        return None
    if t0 is None or not (np.isfinite(t0) and np.isfinite(t1) and 0 <= t0 < t1):
        return None
    return t0, t1


def fail(msg):
    sys.stderr.write(f"plot.py: {msg}\n")
    sys.exit(2)


def main(argv=None):
    ap = argparse.ArgumentParser(description="PNG figures of a cvsid results file (schema cvsid-results).")
    ap.add_argument("file", help="results file F.h5")
    ap.add_argument("--out", required=True, help="directory for the PNG files (created if missing)")
    ap.add_argument("--window", help="a recording (/record): draw only T0:T1 (s) instead of pages")
    ap.add_argument("--page", type=float, default=60.0, help="a recording: seconds per page (default 60)")
    ap.add_argument("--max-pages", type=int, default=20, help="a recording: at most this many pages (default 20)")
    a = ap.parse_args(argv)
    window = None
    if a.window is not None:
        window = parse_window(a.window)
        if window is None:
            fail(f"--window {a.window!r} must be T0:T1 in seconds with 0 <= T0 < T1")
    if not (np.isfinite(a.page) and a.page > 0):
        fail(f"--page {a.page:g} must be > 0 s")
    if a.max_pages < 1:
        fail(f"--max-pages {a.max_pages} must be >= 1")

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
        p = Plotter(f, a.out, a.file, window, a.page, a.max_pages)
        p.simulation()
        p.batch()
        p.fit()
        p.population()
        p.study()
        p.tune()
        p.record()
    if p.failed:
        sys.stderr.write(f"plot.py: {a.file}: {len(p.failed)} figure(s) failed: {', '.join(p.failed)}\n")
        return 1
    if not p.written:
        sys.stderr.write(f"plot.py: {a.file}: nothing to plot (no /simulation, /batch, /fit, /population, /study, /tune or /record data)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
