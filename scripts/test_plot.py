#!/usr/bin/python3
"""Self-test of scripts/plot.py: fake results files of every kind, written with h5py in a temp dir.

Usage: /usr/bin/python3 scripts/test_plot.py      (prints 'N passed, M failed'; exit 0 iff M == 0)
Checks, per kind: plot.py exits 0 without warnings, prints the PNGs it writes, and each expected PNG
exists and is non-empty; sparse files skip figures without crashing; files that are missing, not
HDF5 or not schema "cvsid-results" give a non-zero exit and a one-line message.
"""
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
PLOT = os.path.join(HERE, "plot.py")
STR = h5py.string_dtype()
MMHG = 133.322368


def new_file(path, **root_attrs):
    f = h5py.File(path, "w")
    f.attrs["schema"] = "cvsid-results"
    f.attrs["schema_version"] = 1
    f.attrs["engine_version"] = "test"
    for k, v in root_attrs.items():
        f.attrs[k] = v
    return f


def strings(g, name, values, fixed=False):
    if fixed:  # fixed-length bytes, as some writers produce
        g.create_dataset(name, data=np.array([v.encode() for v in values], dtype="S16"))
    else:
        g.create_dataset(name, data=np.array(values, dtype=object), dtype=STR)


def semisine(t, T, tsys, ps, pd):
    tau = np.mod(t, T)
    return np.where(tau < tsys, pd + (ps - pd) * np.sin(np.pi * np.clip(tau, 0, tsys) / tsys), pd)


def write_open_loop(path, model_on_root=False, readings=True):
    t = np.arange(0, 30.0, 1e-3)
    T = 0.75
    plv = semisine(t, T, 0.34, 120, 5)
    prv = semisine(t, T, 0.34, 21, 2)
    ph = 2 * np.pi * t / T
    obs = {"p_lv": plv, "p_rv": prv, "p_ao": 100 + 20 * np.sin(ph), "p_sa": 92 + 11 * np.sin(ph - 0.3),
           "p_sv": 9.5 + 0.05 * np.sin(ph), "p_ra": 4 + 2 * np.sin(ph), "p_pa": 13 + 7 * np.sin(ph),
           "p_par": 11 + 4 * np.sin(ph - 0.4), "p_pv": 6.5 + 0.3 * np.sin(ph), "p_la": 5.7 + 0.7 * np.sin(ph)}
    with new_file(path, **({"model": "open-loop"} if model_on_root else {})) as f:
        g = f.create_group("simulation")
        if not model_on_root:
            g.attrs["model"] = "open-loop"
        g["time_s"] = t
        o = g.create_group("observables")
        for k, v in obs.items():
            o[k] = v
        if readings:
            rt = np.arange(1, 41) * T
            g["reading_time_s"] = rt
            o["sbp_ao"] = 119.5 + np.exp(-rt / 10)
            o["dbp_ao"] = 80.5 + 2 * np.exp(-rt / 10)


def write_baroreflex(path):
    t = np.linspace(0, 300, 3001)
    mp = 95 + 15 * np.clip((t - 60) / 120, 0, 1)
    bp = 1 / (1 + np.exp(-(mp - 104) / 18))
    with new_file(path) as f:
        g = f.create_group("simulation")
        g.attrs["model"] = "baroreflex"
        g.attrs["inputs"] = "data/thesis/tmt.csv"
        g["time_s"] = t
        o = g.create_group("observables")
        o["map"] = mp
        o["b_prime"] = bp
        o["b_b"] = bp * 1.02
        o["s"] = bp * 0.98
        o["emax"] = 1.69 * 1.24 - 0.48 * bp
        o["esp"] = (1.69 * 1.24 - 0.48 * bp) * 50


def write_controller(path):
    t = np.linspace(0, 1000, 5001)
    pref = 95 + 10 * np.sin(t / 150)
    with new_file(path) as f:
        g = f.create_group("simulation")
        g.attrs["model"] = "controller"
        g.attrs["alpha"] = 8.5
        g["time_s"] = t
        o = g.create_group("observables")
        o["p_ref"] = pref
        o["p_sa"] = 0.8927 * pref
        o["u"] = 0.8927 * pref * (1 + 1.33e6 / 6e7)


def write_closed_loop(path):
    t = np.arange(0, 60.0, 1e-3)  # 60000 samples: exercises the envelope drawing
    hr = 80 + 40 * np.clip((t - 20) / 30, 0, 1)
    phase = np.cumsum(hr / 60) * 1e-3
    a = np.where(np.mod(phase, 1) < 0.45, np.sin(np.pi * np.mod(phase, 1) / 0.45), 0)
    with new_file(path) as f:
        g = f.create_group("simulation")
        g.attrs["model"] = "closed-loop"
        g["time_s"] = t
        o = g.create_group("observables")
        o["p_lv"] = 5 + 115 * a
        o["p_rv"] = 2 + 20 * a
        o["p_ao"] = 95 + 20 * np.sin(2 * np.pi * phase)
        o["p_sa"] = 92 + 12 * np.sin(2 * np.pi * phase - 0.3)
        o["p_pa"] = 13 + 7 * np.sin(2 * np.pi * phase)
        o["emax"] = 1.968 - 0.01 * np.clip((t - 20) / 30, 0, 1)
        o["hr"] = hr
        o["workload"] = np.clip((t - 20) / 30, 0, 1)
        rt = np.arange(5, 60, 5.0)
        g["reading_time_s"] = rt
        o["sbp_ao"] = 115 + 0.3 * rt
        o["dbp_ao"] = 76 + 0.1 * rt
        o["sbp_sa"] = 104 + 0.3 * rt
        o["dbp_sa"] = 80 + 0.1 * rt


def write_batch(path):
    rng = np.random.default_rng(1)
    n, r = 30, 40
    with new_file(path) as f:
        g = f.create_group("batch")
        g["reading_time_s"] = np.arange(r) * 5.0
        o = g.create_group("observables")
        o["sbp_ao"] = 120 + rng.normal(0, 5, (n, 1)) + np.linspace(0, 20, r)
        o["dbp_ao"] = 80 + rng.normal(0, 3, (n, 1)) + np.linspace(0, 8, r)
        st = np.zeros(n, int)
        st[3] = 2
        g["status"] = st


def write_fit(path, n=14, with_profiles=True, first_id=100, names=("K1", "T1", "K2", "T2")):
    rng = np.random.default_rng(2 + first_id)
    names = list(names)
    ids = [f"P{first_id + i:05d}" for i in range(n)]
    est = np.array([2.0, 4.0, 0.48, 10.0]) * (1 + 0.1 * rng.normal(size=(n, 4)))
    se = 0.05 * np.abs(est)
    se[4, 1] = np.nan  # not identifiable
    est[2, :] = np.nan  # failed fit
    with new_file(path) as f:
        g = f.create_group("fit")
        strings(g, "param_names", names)
        strings(g, "patient_id", ids)
        g["age"] = rng.integers(20, 75, n).astype(float)
        strings(g, "sex", ["M" if i % 2 else "F" for i in range(n)], fixed=True)
        g["estimate"] = est
        g["std_error"] = se
        g["ci95_low"] = est - 1.96 * se
        g["ci95_high"] = est + 1.96 * se
        st = np.zeros(n, int)
        st[1], st[2] = 1, 2
        g["status"] = st
        g["rmse_mmHg"] = rng.uniform(2, 5, n)
        tr = g.create_group("traces")
        for pid in ids:
            t = np.arange(0, 1000, 5.0)
            h = tr.create_group(pid)
            h["time_s"] = t
            h["sbp_model"] = 120 + 25 * np.sin(t / 400)
            h["dbp_model"] = 80 + 10 * np.sin(t / 400)
            sd = 120 + 25 * np.sin(t / 400) + rng.normal(0, 3, t.size)
            sd[::7] = np.nan  # not measured
            h["sbp_data"] = sd
            h["dbp_data"] = 80 + 10 * np.sin(t / 400) + rng.normal(0, 3, t.size)
        P = len(names)
        corr = np.tile(np.eye(P), (n, 1, 1))
        corr[:, 0, 1] = corr[:, 1, 0] = rng.uniform(-0.99, 0.99, n)
        corr[2] = np.nan  # failed fit
        g["correlation"] = corr
        S = 5  # starts per patient: the lowest cost found by most of them, one stuck higher
        sg = g.create_group("starts")
        sg["patient_index"] = np.repeat(np.arange(n), S)
        c = np.tile([1.0, 1.0 + 1e-9, 1.0, 40.0, 1.0], n) * rng.uniform(50, 150, n * S)
        sg["cost"] = c
        sg["start"] = rng.uniform(0.1, 10, (n * S, P))
        sg["end"] = rng.uniform(0.1, 10, (n * S, P))
        sg["iterations"] = rng.integers(3, 30, n * S)
        sst = np.zeros(n * S, int)
        sst[3::S] = 1
        sst[2 * S:3 * S] = 2
        sg["status"] = sst
        if with_profiles:
            pr = g.create_group("profiles/K2")
            v = est[:, 2:3] * np.linspace(0.7, 1.3, 15)
            pr["value"] = v
            pr["chi2"] = 100 + 400 * ((v - est[:, 2:3]) / est[:, 2:3]) ** 2
            pr["threshold"] = 103.84


def write_study(path, covariate_group=False):
    rng = np.random.default_rng(3)
    m = 200
    pn = ["K1", "K2", "T2"] + ([] if covariate_group else ["age", "sex"])
    on = ["peak_sbp_ao", "mean_emax"]
    X = np.column_stack([rng.uniform(1.5, 2.5, m), rng.uniform(0.3, 0.6, m), rng.uniform(5, 15, m)]
                        + ([] if covariate_group else [rng.integers(20, 80, m).astype(float),
                                                       rng.integers(0, 2, m).astype(float)]))
    age = rng.integers(20, 80, m).astype(float) if covariate_group else X[:, 3]
    Y = np.column_stack([150 + 10 * X[:, 1] - 0.2 * age + rng.normal(0, 1, m), 1.97 - 0.1 * X[:, 1]])
    with new_file(path) as f:
        g = f.create_group("study")
        strings(g, "param_names", pn)
        strings(g, "output_names", on)
        g["samples"] = X
        g["outputs"] = Y
        st = np.zeros(m, int)
        st[5] = 2
        g["status"] = st
        P, Q = len(pn), len(on)
        s = g.create_group("sobol")
        s["S1"] = rng.uniform(0, 0.5, (P, Q))
        s["ST"] = s["S1"][()] + 0.1
        s["S1_conf"] = np.full((P, Q), 0.05)
        s["ST_conf"] = np.full((P, Q), 0.04)
        mo = g.create_group("morris")
        mo["mu_star"] = rng.uniform(0, 5, (P, Q))
        mo["sigma"] = rng.uniform(0, 3, (P, Q))
        if covariate_group:
            c = g.create_group("covariates")
            c["age"] = age
            strings(c, "sex", ["M" if i % 3 else "F" for i in range(m)])


def write_tune(path, by_index=False):
    alpha = np.geomspace(1, 100, 12)
    with new_file(path) as f:
        g = f.create_group("tune")
        strings(g, "param_names", ["alpha"])
        strings(g, "metric_names", ["rmse_mmHg", "steady_state_error", "max_u_mmHg"])
        g["grid"] = alpha[:, None]
        g["metrics"] = np.column_stack([10 / (1 + alpha), 1 / (1 + alpha), 100 + alpha])
        stable = np.ones(alpha.size, int)
        stable[-2:] = 0
        g["stable"] = stable
        o = g.create_group("optimum")
        if by_index:
            o["index"] = np.array([7])
        else:
            o.attrs["alpha"] = 20.0
        t = np.linspace(0, 1000, 2001)
        o["time_s"] = t
        o["p_ref"] = 95 + 10 * np.sin(t / 150)
        o["p_sa"] = 0.95 * (95 + 10 * np.sin(t / 150))
        o["u"] = 0.97 * (95 + 10 * np.sin(t / 150))


def write_record(path, beats=True):
    """/record of `cvsid import wfdb --signals`: ABP at 125 Hz for 150 s (75 bpm), ECG at 250 Hz, a
    null stretch (NaN) in the ABP; beats judged with two rejected (pulse, flat)."""
    fs, T = 125.0, 0.8
    t = np.arange(int(150 * fs)) / fs
    abp = semisine(t, T, 0.3, 120, 80)
    abp[5000:5200] = np.nan
    with new_file(path) as f:
        g = f.create_group("record")
        g.attrs.update({"name": "syn", "fs_hz": fs, "n_frames": t.size, "n_signals": 2, "base_time": "10:00:00"})
        for k, (name, units, rate, y) in enumerate([("ABP", "mmHg", fs, abp),
                                                    ("II", "mV", 2 * fs, np.sin(np.arange(2 * t.size) / 20))]):
            d = g.create_dataset(f"signals/{k}", data=y)
            d.attrs.update({"name": name, "units": units, "fs_hz": rate, "samples_per_frame": int(rate / fs),
                            "gain": 20.0, "baseline": 0, "calibrated": 1, "format": 212})
            for c, v in (("first_sample", [0]), ("count", [y.size]), ("gain", [20.0]), ("baseline", [0]),
                         ("format", [212])):
                g[f"calibration/{k}/{c}"] = np.array(v)
        if beats:
            on = np.arange(0.2, 149, T)
            n = on.size
            b = g.create_group("beats")
            b.attrs.update({"channel": "ABP", "signal": 0, "n_onsets": n + 1, "gaps": 1, "gap_s": 1.6})
            b["onset_s"], b["end_s"] = on, on + T
            b["sbp_mmHg"], b["dbp_mmHg"] = np.full(n, 120.0), np.full(n, 80.0)
            b["sbp_s"], b["dbp_s"] = on + 0.15, on
            verdict = np.zeros(n, int)
            verdict[[10, 100]] = [4, 2]  # pulse, flat
            b["verdict"] = verdict
            strings(b, "verdict_names", ["accepted", "clipped", "flat", "pressure", "pulse", "hr", "jump"])


def run_plot(h5, out, args=()):
    return subprocess.run([sys.executable, PLOT, h5, "--out", out, *args], capture_output=True, text=True)


def write_population(path, diagnostics=True):
    """/population of 12 patients, K2 random with an age term, 2 readings each (rest, peak), and
    /population/diagnostics with a VPC stratified by sex and a 5-replicate bootstrap."""
    rng = np.random.default_rng(5)
    n, m = 12, 24
    sex = ["M" if i % 2 else "F" for i in range(n)]
    age = np.linspace(30, 70, n)
    eta = rng.normal(0, 0.3, (n, 1))
    with new_file(path) as f:
        g = f.create_group("population")
        g.attrs["population_version"] = 2
        g.attrs["outer_iterations"] = 3
        g.attrs["m2ll"] = 100.0
        strings(g, "theta_names", ["K2:intercept", "K2:age"])
        strings(g, "theta_kind", ["covariate", "covariate"])
        strings(g, "theta_param", ["K2", "K2"])
        strings(g, "theta_term", ["intercept", "age - 40"])
        for k, v in (("theta", [-0.7, -0.01]), ("theta_se", [0.05, 0.004]), ("theta_ci95_low", [-0.8, -0.018]),
                     ("theta_ci95_high", [-0.6, -0.002])):
            g[k] = np.array(v)
        g["theta_cov"] = np.diag([0.0025, 1.6e-5])
        strings(g, "random_names", ["K2"])
        for k, v in (("omega", 0.3), ("omega_se", 0.05), ("omega_ci95_low", 0.2), ("omega_ci95_high", 0.4),
                     ("shrinkage", 0.2)):
            g[k] = np.array([v])
        g["sigma_mmHg"] = np.array([5.0, 0.5, 4.1, 6.1])
        g["m2ll_trace"] = np.array([120.0, 105.0, 100.0])
        g["outer_wall_s"] = np.ones(3)
        g["step_halvings"] = np.zeros(3, int)
        g["step_extrapolation"] = np.ones(3)
        p = g.create_group("patients")
        strings(p, "patient_id", [f"P{i}" for i in range(n)])
        p["age"] = age
        strings(p, "sex", sex)
        p["status"] = np.zeros(n, int)
        strings(p, "message", [""] * n)
        p["n_readings"] = np.full(n, 2)
        p["n_simulations"] = np.full(n, 9)
        p["rmse_mmHg"] = np.full(n, 4.0)
        pop = np.exp(-0.7 - 0.01 * (age - 40))[:, None]
        p["eta"] = eta
        p["eta_se"] = np.full((n, 1), 0.1)
        p["individual"] = pop * np.exp(eta)
        p["population"] = pop
        p["population_ci95_low"] = pop * 0.9
        p["population_ci95_high"] = pop * 1.1
        r = g.create_group("readings")
        r["patient_index"] = np.repeat(np.arange(n), 2)
        strings(r, "kind", ["SBP", "DBP"] * n)
        r["time_s"] = np.tile([15.0, 60.0], n)
        obs = np.tile([130.0, 80.0], n) + rng.normal(0, 5, m)
        r["observed"] = obs
        r["ipred"] = obs + rng.normal(0, 3, m)
        r["pred"] = obs + rng.normal(0, 6, m)
        if not diagnostics:
            return
        d = g.create_group("diagnostics")
        d.attrs["diagnostics_version"] = 1
        d.attrs["eps_shrinkage"] = 0.1
        d["pred_sim"] = obs + rng.normal(0, 6, m)
        d["cwres"] = rng.normal(0, 1, m)
        d["iwres"] = rng.normal(0, 1, m)
        strings(d, "patient_message", [""] * n)
        strings(d, "covariate_names", ["age", "sex_female"])
        d["covariates"] = np.column_stack([age, [1.0 if s == "F" else 0.0 for s in sex]])
        d["eta_shrinkage_sd"] = np.array([0.2])
        d["eta_shrinkage_var"] = np.array([0.36])
        d["omega_rse"] = np.array([0.17])
        d["theta_rse"] = np.array([0.07, 0.4])
        # VPC: strata F, M x kinds DBP, SBP x 1 stage = 4 bins, 10 replicates
        v = d.create_group("vpc")
        v.attrs["replicates"] = 10
        v.attrs["coverage90"] = 0.9
        V = 4
        strings(v, "stratum", ["F", "F", "M", "M"])
        strings(v, "kind", ["DBP", "SBP"] * 2)
        v["stage"] = np.zeros(V, int)
        for k in ("time_s_low", "time_s_high", "time_s_median"):
            v[k] = np.full(V, 15.0)
        v["n_obs"] = np.full(V, 6)
        v["inside90"] = np.full(V, 0.9)
        base = np.array([[70.0, 80, 90], [120, 130, 140]] * 2)
        v["observed"] = base + 1
        v["simulated_low"] = base - 4
        v["simulated_median"] = base
        v["simulated_high"] = base + 4
        v["replicate"] = base[:, None, :] + rng.normal(0, 2, (V, 10, 3))
        d["vpc_bin"] = np.tile([0, 1], n)
        b = d.create_group("bootstrap")
        b.attrs["n_used"] = 5
        names = ["K2:intercept", "K2:age", "omega:K2", "sigma"]
        strings(b, "param_names", names)
        b["estimate"] = np.array([-0.7, -0.01, 0.3, 5.0])
        b["asymptotic_ci95_low"] = np.array([-0.8, -0.018, 0.2, 4.1])
        b["asymptotic_ci95_high"] = np.array([-0.6, -0.002, 0.4, 6.1])
        b["percentile_ci95_low"] = np.array([-0.82, -0.02, 0.18, 4.0])
        b["median"] = np.array([-0.7, -0.01, 0.29, 5.0])
        b["percentile_ci95_high"] = np.array([-0.61, 0.0, 0.41, 6.3])
        b["replicate_index"] = np.arange(5)
        b["replicate_converged"] = np.ones(5, int)
        b["replicate_m2ll"] = np.full(5, 100.0)
        strings(b, "replicate_message", ["converged"] * 5)
        b["replicate_estimate"] = b["estimate"][()][None, :] + rng.normal(0, 0.01, (5, 4))
        b["replicate_sample"] = rng.integers(0, n, (5, n))


class Runner:
    def __init__(self, tmp):
        self.tmp = tmp
        self.passed = 0
        self.failed = 0

    def check(self, name, ok, detail=""):
        if ok:
            self.passed += 1
            print(f"PASS {name}")
        else:
            self.failed += 1
            print(f"FAIL {name}: {detail}")

    def kind(self, name, writer, expected, absent=(), plot_args=(), **kw):
        h5 = os.path.join(self.tmp, name + ".h5")
        out = os.path.join(self.tmp, "out_" + name)
        writer(h5, **kw)
        r = run_plot(h5, out, plot_args)
        self.check(f"{name}: exit 0", r.returncode == 0, f"rc={r.returncode} stderr={r.stderr.strip()}")
        self.check(f"{name}: no warnings", "warning" not in r.stderr.lower(), r.stderr.strip())
        printed = {os.path.basename(x) for x in r.stdout.split()}
        for png in expected:
            p = os.path.join(out, png)
            self.check(f"{name}: {png}", os.path.isfile(p) and os.path.getsize(p) > 0 and png in printed,
                       f"exists={os.path.isfile(p)} printed={png in printed} stdout={sorted(printed)}")
        for png in absent:
            self.check(f"{name}: no {png}", not os.path.exists(os.path.join(out, png)), "written")
        on_disk = set(os.listdir(out)) if os.path.isdir(out) else set()
        self.check(f"{name}: printed list == files written", printed == on_disk,
                   f"printed={sorted(printed)} disk={sorted(on_disk)}")

    def bad(self, name, path, fragment):
        r = run_plot(path, os.path.join(self.tmp, "out_" + name))
        msg = r.stderr.strip()
        self.check(f"{name}: non-zero exit", r.returncode != 0, f"rc={r.returncode}")
        self.check(f"{name}: one-line message naming the file",
                   fragment in msg and os.path.basename(path) in msg and len(msg.splitlines()) == 1,
                   repr(msg))


def main():
    with tempfile.TemporaryDirectory(prefix="cvsid_test_plot_") as tmp:
        t = Runner(tmp)
        t.kind("open_loop", write_open_loop, ["fig_3_6_ventricular_inputs.png", "fig_3_7_systemic_pulmonary.png",
                                              "fig_sim_full_run.png", "fig_sim_beatwise_bp.png"])
        t.kind("open_loop_root_attr", write_open_loop, ["fig_3_6_ventricular_inputs.png",
                                                        "fig_3_7_systemic_pulmonary.png"],
               absent=["fig_sim_beatwise_bp.png"], model_on_root=True, readings=False)
        t.kind("baroreflex", write_baroreflex, ["fig_4_9_baroreflex.png", "fig_baroreflex_signals.png"])
        t.kind("controller", write_controller, ["fig_4_12_controller.png"])
        t.kind("closed_loop", write_closed_loop, ["fig_closed_loop.png", "fig_closed_loop_last_beats.png",
                                                  "fig_sim_beatwise_bp.png"])
        t.kind("batch", write_batch, ["batch_bp_traces.png", "batch_hist_final.png"])
        t.kind("fit", write_fit, ["fit_traces_1.png", "fit_traces_2.png", "fit_estimates.png",
                                  "fit_K1_vs_age.png", "fit_T1_vs_age.png", "fit_K2_vs_age.png",
                                  "fit_T2_vs_age.png", "fit_profile_K2_1.png", "fit_profile_K2_2.png",
                                  "fit_starts_1.png", "fit_starts_2.png", "fit_correlation_1.png",
                                  "fit_correlation_2.png"])

        def running_fit(p):  # OUT.part of a running fit: patients 5.. not committed (status -1, no trace)
            write_fit(p, with_profiles=False)
            with h5py.File(p, "a") as f:
                st = f["fit/status"][()]
                st[5:] = -1
                f["fit/status"][...] = st
                for k in ("estimate", "ci95_low", "ci95_high", "correlation"):
                    v = f["fit/" + k][()]
                    v[5:] = np.nan
                    f["fit/" + k][...] = v
                ss = f["fit/starts/status"][()]
                ss[5 * 5:] = -1
                f["fit/starts/status"][...] = ss
                for pid in list(f["fit/traces"])[5:]:
                    del f["fit/traces/" + pid]

        t.kind("running_fit", running_fit, ["fit_traces_1.png", "fit_estimates.png", "fit_starts_1.png",
                                            "fit_correlation_1.png"],
               absent=["fit_traces_2.png", "fit_starts_2.png", "fit_correlation_2.png"])
        t.kind("study", write_study, ["study_sobol_peak_sbp_ao.png", "study_sobol_mean_emax.png",
                                      "study_morris_peak_sbp_ao.png", "study_morris_mean_emax.png",
                                      "study_peak_sbp_ao_vs_age.png", "study_mean_emax_vs_age.png",
                                      "study_scatter_peak_sbp_ao.png"])
        t.kind("study_covariates", write_study, ["study_peak_sbp_ao_vs_age.png", "study_sobol_mean_emax.png"],
               covariate_group=True)
        t.kind("tune", write_tune, ["tune_metrics.png", "tune_optimum_tracking.png"])
        pop_figs = ["population_K2_vs_age.png", "population_obs_vs_pred.png", "population_residuals_vs_age.png"]
        t.kind("population", write_population,
               pop_figs + ["population_vpc_F_DBP.png", "population_vpc_F_SBP.png", "population_vpc_M_DBP.png",
                           "population_vpc_M_SBP.png", "population_cwres.png", "population_eta_qq.png",
                           "population_eta_vs_covariates.png", "population_bootstrap.png"])
        t.kind("population_without_diagnostics", write_population, pop_figs,
               absent=["population_cwres.png", "population_eta_qq.png"], diagnostics=False)
        t.kind("tune_by_index", write_tune, ["tune_metrics.png", "tune_optimum_tracking.png"], by_index=True)
        t.kind("record", write_record, ["record_overview.png", "record_page_001.png", "record_page_002.png",
                                        "record_page_003.png"], absent=["record_page_004.png"])
        t.kind("record_window", write_record, ["record_overview.png", "record_window_30-45.5s.png"],
               absent=["record_page_001.png"], plot_args=("--window", "30:45.5"))
        t.kind("record_no_beats", write_record, ["record_overview.png", "record_page_001.png"],
               absent=["record_page_002.png"], plot_args=("--page", "100", "--max-pages", "1"), beats=False)

        def killed_study(p):  # a killed run: outputs and status shorter than samples
            write_study(p)
            with h5py.File(p, "a") as f:
                y = f["study/outputs"][()]
                del f["study/outputs"], f["study/status"], f["study/sobol"], f["study/morris"]
                f["study/outputs"] = y[:120]
                f["study/status"] = np.zeros(110, int)

        t.kind("killed_study", killed_study, ["study_peak_sbp_ao_vs_age.png", "study_scatter_mean_emax.png"],
               absent=["study_sobol_mean_emax.png"])

        def failed_sim(p):
            write_controller(p)
            with h5py.File(p, "a") as f:
                f["simulation"].attrs["status"] = 2
                f["simulation"].attrs["message"] = "step size collapse at t = 12.3 s"

        t.kind("failed_simulation", failed_sim, ["fig_4_12_controller.png"])

        # sparse files: figures whose data are absent are skipped, nothing crashes
        def sparse_fit(p):
            with new_file(p) as f:
                g = f.create_group("fit")
                strings(g, "param_names", ["K2"])
                g["estimate"] = np.array([[0.5], [0.45]])

        def sparse_all(p):
            with new_file(p) as f:
                f.create_group("simulation").attrs["model"] = "open-loop"
                f["simulation/time_s"] = np.arange(10.0)
                f.create_group("simulation/observables")
                f.create_group("batch")
                strings(f.create_group("study"), "param_names", ["K2"])
                f.create_group("tune/optimum")
                f.create_group("fit/traces/P1")

        def sim_no_model(p):  # neither attribute: the model is inferred from the observables
            with new_file(p) as f:
                g = f.create_group("simulation")
                g["time_s"] = np.linspace(0, 10, 101)
                g["observables/p_ref"] = np.full(101, 95.0)
                g["observables/p_sa"] = np.full(101, 85.0)
                g["observables/u"] = np.full(101, 87.0)

        t.kind("sparse_fit", sparse_fit, ["fit_estimates.png"], absent=["fit_traces_1.png", "fit_K2_vs_age.png"])
        t.kind("sparse_all", sparse_all, [], absent=["fig_3_6_ventricular_inputs.png"])
        t.kind("inferred_model", sim_no_model, ["fig_4_12_controller.png"])

        # files that are not cvsid results
        t.bad("missing", os.path.join(tmp, "does_not_exist.h5"), "no such file")
        txt = os.path.join(tmp, "notes.h5")
        with open(txt, "w") as fh:
            fh.write("not hdf5\n")
        t.bad("not_hdf5", txt, "not a cvsid results file")
        other = os.path.join(tmp, "other_schema.h5")
        with h5py.File(other, "w") as f:
            f.attrs["schema"] = "something-else"
            f["x"] = np.arange(3)
        t.bad("other_schema", other, "not a cvsid results file")
        noattr = os.path.join(tmp, "no_schema.h5")
        with h5py.File(noattr, "w") as f:
            f["simulation/time_s"] = np.arange(3.0)
        t.bad("no_schema", noattr, "not a cvsid results file")


        print(f"{t.passed} passed, {t.failed} failed")
        return 0 if t.failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
