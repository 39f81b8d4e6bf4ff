"""Readers of cvsid results files (docs/schema.md) into pandas DataFrames.

Every reader opens the file, reads only the datasets its frame needs (h5py reads a dataset
when it is sliced, so a large file is never loaded whole) and closes it again. The frames of
:func:`cvsid.fit` and :func:`cvsid.study` results are built by the same functions, so plots
take either.

    read_root(path)                  root attributes (schema, engine_version, command_line, config, ...)
    read_simulation(path, ...)       /simulation trajectory: one row per sample, a time window and columns on request
    read_simulation_readings(path)   /simulation beat-wise readings: one row per reading
    read_batch(path)                 /batch: one row per instance (status, message, steps, parameters)
    read_batch_readings(path, ...)   /batch readings: one row per (instance, reading time)
    read_fit(path)                   /fit: one row per patient (estimates, intervals, status, ...)
    read_fit_traces(path, ...)       /fit/traces: one row per (patient, reading)
    read_fit_starts(path)            /fit/starts: one row per multistart start
    read_fit_profiles(path)          /fit/profiles: one row per (patient, parameter, profile point)
    read_fit_correlation(path)       /fit/correlation: one row per (patient, parameter pair)
    read_study(path)                 /study: one row per sample (factors, outputs, status, covariates)
    read_study_indices(path)         /study/sobol and /study/morris: one row per (factor, output)
    read_tune(path)                  /tune grid: one row per candidate (parameters, metrics, stability)
    read_tune_optimum(path)          /tune/optimum: a dict (values, constraints, reference run frame)
    read_signals(path)               /record: a Recording (signals per rate, channels, calibration, beats)

Missing numbers are NaN as in the file; a row not committed yet (status -1 of an unfinished
``.part`` file) is kept, with its status.
"""
import os

import numpy as np
import pandas as pd

try:
    import h5py
except ImportError as e:  # pragma: no cover - Debian's python3-h5py is a dependency
    raise ImportError("cvsid.readers needs h5py (Debian: python3-h5py)") from e

SCHEMA = "cvsid-results"
SCHEMA_VERSION = 1
Z95 = 1.959963984540054  # the 97.5 % normal quantile: 95 % intervals


class SchemaError(ValueError):
    """The file is not a cvsid results file, or lacks the group a reader needs."""


def _open(path, group):
    if not os.path.exists(path):
        raise SchemaError(f"{path}: no such results file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise SchemaError(f"{path}: not an HDF5 file ({e})") from e
    schema = f.attrs.get("schema")
    if isinstance(schema, bytes):
        schema = schema.decode()
    if schema != SCHEMA:
        f.close()
        raise SchemaError(f"{path}: not a cvsid results file (root attribute schema={schema!r})")
    version = int(f.attrs.get("schema_version", -1))
    if version != SCHEMA_VERSION:
        f.close()
        raise SchemaError(f"{path}: schema_version {version}; this reader knows {SCHEMA_VERSION}")
    if group is not None and group not in f:
        holds = ", ".join("/" + k for k in sorted(f.keys())) or "nothing"
        f.close()
        raise SchemaError(f"{path}: no {group} group (this file holds {holds})")
    return f


def _attr(obj, name, default=None):
    v = obj.attrs.get(name, default)
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _strs(ds):
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def read_root(path):
    """The root attributes as a dict (docs/schema.md "Root attributes")."""
    with _open(path, None) as f:
        return {k: _attr(f, k) for k in f.attrs.keys()}


# ---- /simulation


def _is_reading(name):
    """A beat-wise reading of /simulation/observables: sbp_<site>, dbp_<site>, map_<site> and
    model D's sv, co, svr (docs/schema.md)."""
    return name.startswith(("sbp_", "dbp_", "map_")) or name in ("sv", "co", "svr")


def read_simulation(path, columns=None, t0=None, t1=None, states=False):
    """The sampled trajectory of /simulation: a DataFrame indexed by ``time_s``.

    columns: observable names to read (default: all continuous observables); t0, t1: read only
    samples within [t0, t1] s; states: add the state columns (SI units, docs/schema.md) as well.
    Attributes of /simulation are in ``frame.attrs`` (model, status, message, steady, beats, ...).
    """
    with _open(path, "/simulation") as f:
        return simulation_frame(f["/simulation"], columns, t0, t1, states, path)


def simulation_frame(g, columns=None, t0=None, t1=None, states=False, path=""):
    """read_simulation's frame of an open /simulation group g (h5py)."""
    t = g["time_s"][()]
    lo = 0 if t0 is None else int(np.searchsorted(t, t0, side="left"))
    hi = len(t) if t1 is None else int(np.searchsorted(t, t1, side="right"))
    obs = g["observables"] if "observables" in g else {}
    names = [k for k in obs.keys() if obs[k].shape == t.shape and not _is_reading(k)] if columns is None else list(columns)
    data = {}
    for n in names:
        if n not in obs:
            raise SchemaError(f"{path}: /simulation/observables has no {n} (has {', '.join(sorted(obs.keys()))})")
        data[n] = obs[n][lo:hi]
    if states and "states" in g:
        st = g["states"][lo:hi, :]
        for j, n in enumerate(_strs(g["state_names"])):
            data[f"state_{n}"] = st[:, j]
    frame = pd.DataFrame(data, index=pd.Index(t[lo:hi], name="time_s"))
    frame.attrs = {k: _attr(g, k) for k in g.attrs.keys()}
    return frame


def read_simulation_readings(path):
    """The beat-wise readings of /simulation: one row per reading (reading_time_s, sbp_ao, ...)."""
    with _open(path, "/simulation") as f:
        return simulation_readings_frame(f["/simulation"])


def simulation_readings_frame(g):
    """read_simulation_readings' frame of an open /simulation group g (h5py)."""
    rt = g["reading_time_s"][()] if "reading_time_s" in g else np.zeros(0)
    obs = g["observables"] if "observables" in g else {}
    data = {"reading_time_s": rt}
    for n in sorted(obs.keys()):
        if _is_reading(n) and obs[n].shape == rt.shape:
            data[n] = obs[n][()]
    frame = pd.DataFrame(data)
    frame.attrs = {k: _attr(g, k) for k in g.attrs.keys()}
    return frame


# ---- /batch


def _reading_order(name):
    """sbp_ao, dbp_ao, map_ao, sbp_sa, ...: by site, then SBP, DBP, MAP."""
    kind, _, site = name.partition("_")
    return site, {"sbp": 0, "dbp": 1, "map": 2}.get(kind, 3), name


def batch_frame(instance_id, status, message, steps, param_names, params, extra=None):
    """One row per instance: instance_id, status, message, steps, then every parameter."""
    data = {"instance_id": list(instance_id), "status": np.asarray(status, dtype=np.int64),
            "message": list(message), "steps": np.asarray(steps, dtype=np.int64)}
    for k, v in (extra or {}).items():
        data[k] = v
    params = np.asarray(params, dtype=float).reshape(len(data["instance_id"]), len(param_names))
    for j, n in enumerate(param_names):
        data[n] = params[:, j]
    return pd.DataFrame(data)


def batch_readings_frame(instance_id, reading_time, readings, rows=None):
    """One row per (instance, reading time); readings: name -> (N, R) array."""
    ids = np.asarray(list(instance_id), dtype=object)
    rows = np.arange(len(ids)) if rows is None else np.asarray(rows)
    R = len(reading_time)
    data = {"instance_id": np.repeat(ids[rows], R), "reading_time_s": np.tile(np.asarray(reading_time), len(rows))}
    for n, v in sorted(readings.items(), key=lambda kv: _reading_order(kv[0])):
        data[n] = np.asarray(v).reshape(-1, R)[rows if v.shape[0] == len(ids) else slice(None)].reshape(-1)
    return pd.DataFrame(data)


def read_batch(path):
    """/batch: one row per instance (instance_id, status, message, steps, the parameters;
    steady, beats, steady_change, steady_time_s with --until-steady). Attributes in ``attrs``."""
    with _open(path, "/batch") as f:
        g = f["/batch"]
        extra = {k: g[k][()] for k in ("steady", "beats", "steady_change", "steady_time_s") if k in g}
        frame = batch_frame(_strs(g["instance_id"]), g["status"][()], _strs(g["message"]), g["steps"][()],
                            _strs(g["param_names"]), g["params"][()], extra)
        frame.attrs = {k: _attr(g, k) for k in g.attrs.keys()}
        return frame


def read_batch_readings(path, instances=None, names=None):
    """/batch readings: one row per (instance, reading time) with the columns sbp_ao, dbp_ao, ...

    instances: instance ids to read (default all; only their rows are read from the file);
    names: observables to read (default all).
    """
    with _open(path, "/batch") as f:
        g = f["/batch"]
        ids = _strs(g["instance_id"])
        if instances is None:
            rows = np.arange(len(ids))
        else:
            where = {s: i for i, s in enumerate(ids)}
            missing = [s for s in instances if s not in where]
            if missing:
                raise SchemaError(f"{path}: /batch has no instance {missing[0]}")
            rows = np.array(sorted(where[s] for s in instances), dtype=int)
        obs = g["observables"]
        names = sorted(obs.keys()) if names is None else list(names)
        readings = {n: obs[n][rows.tolist(), :] if len(rows) else np.zeros((0, obs[n].shape[1])) for n in names}
        rt = g["reading_time_s"][()]
        ids_sel = [ids[i] for i in rows]
        return batch_readings_frame(ids_sel, rt, readings)


# ---- /fit


def fit_frame(param_names, patient_id, age, sex, status, message, estimate, std_error, lo, hi, identifiable,
              scalars):
    """One row per patient: patient_id, age, sex, status, message, the scalars (cost, rmse_mmHg,
    iterations, n_simulations, wall_s), then per parameter P: P, P_se, P_lo, P_hi, P_identifiable."""
    N, P = len(patient_id), len(param_names)
    data = {"patient_id": list(patient_id), "age": np.asarray(age, dtype=float), "sex": list(sex),
            "status": np.asarray(status, dtype=np.int64), "message": list(message)}
    data.update(scalars)
    shaped = [np.asarray(a, dtype=float).reshape(N, P) for a in (estimate, std_error, lo, hi)]
    ident = np.asarray(identifiable, dtype=np.int64).reshape(N, P)
    for j, n in enumerate(param_names):
        data[n] = shaped[0][:, j]
        data[f"{n}_se"] = shaped[1][:, j]
        data[f"{n}_lo"] = shaped[2][:, j]
        data[f"{n}_hi"] = shaped[3][:, j]
        data[f"{n}_identifiable"] = ident[:, j]
    frame = pd.DataFrame(data)
    frame.attrs["param_names"] = list(param_names)
    return frame


def fit_traces_frame(traces):
    """traces: [(patient_id, dict of time_s, sbp_data, dbp_data, sbp_model, dbp_model)]."""
    parts = []
    for pid, t in traces:
        d = {"patient_id": [pid] * len(t["time_s"])}
        for k in ("time_s", "sbp_data", "dbp_data", "sbp_model", "dbp_model"):
            d[k] = np.asarray(t[k], dtype=float)
        parts.append(pd.DataFrame(d))
    cols = ["patient_id", "time_s", "sbp_data", "dbp_data", "sbp_model", "dbp_model"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=cols)


def fit_starts_frame(param_names, patient_id, patient_index, start, end, cost, iterations, status):
    P = len(param_names)
    patient_index = np.asarray(patient_index, dtype=np.int64)
    start = np.asarray(start, dtype=float).reshape(-1, P)
    end = np.asarray(end, dtype=float).reshape(-1, P)
    data = {"patient_id": [patient_id[i] for i in patient_index], "patient_index": patient_index,
            "cost": np.asarray(cost, dtype=float), "iterations": np.asarray(iterations, dtype=np.int64),
            "status": np.asarray(status, dtype=np.int64)}
    for j, n in enumerate(param_names):
        data[f"{n}_start"] = start[:, j]
        data[f"{n}_end"] = end[:, j]
    return pd.DataFrame(data)


def fit_profiles_frame(patient_id, profiles):
    """profiles: {param: (values (N, K), chi2 (N, K))}."""
    rows = {"patient_id": [], "param": [], "value": [], "chi2": []}
    for name, (v, c) in profiles.items():
        v, c = np.asarray(v, dtype=float), np.asarray(c, dtype=float)
        for i, pid in enumerate(patient_id):
            rows["patient_id"] += [pid] * v.shape[1]
            rows["param"] += [name] * v.shape[1]
            rows["value"] += list(v[i])
            rows["chi2"] += list(c[i])
    return pd.DataFrame(rows)


def fit_correlation_frame(param_names, patient_id, correlation):
    P = len(param_names)
    c = np.asarray(correlation, dtype=float).reshape(len(patient_id), P, P)
    rows = {"patient_id": [], "param_i": [], "param_j": [], "correlation": []}
    for i, pid in enumerate(patient_id):
        for a in range(P):
            for b in range(P):
                rows["patient_id"].append(pid)
                rows["param_i"].append(param_names[a])
                rows["param_j"].append(param_names[b])
                rows["correlation"].append(c[i, a, b])
    return pd.DataFrame(rows)


_FIT_SCALARS = ("cost", "rmse_mmHg", "iterations", "n_simulations", "wall_s")


def read_fit(path):
    """/fit: one row per patient (see :func:`fit_frame`); attrs: model, site, param_names."""
    with _open(path, "/fit") as f:
        g = f["/fit"]
        names = _strs(g["param_names"])
        ids = _strs(g["patient_id"])
        message = _strs(g["message"]) if "message" in g else [""] * len(ids)
        frame = fit_frame(names, ids, g["age"][()], _strs(g["sex"]), g["status"][()], message, g["estimate"][()],
                          g["std_error"][()], g["ci95_low"][()], g["ci95_high"][()], g["identifiable"][()],
                          {k: g[k][()] for k in _FIT_SCALARS if k in g})
        frame.attrs.update({k: _attr(g, k) for k in g.attrs.keys()})
        return frame


def read_fit_traces(path, patients=None):
    """/fit/traces: one row per (patient, reading): time_s, sbp_data, dbp_data, sbp_model,
    dbp_model. patients: ids to read (default every patient with a trace)."""
    with _open(path, "/fit") as f:
        tr = f["/fit/traces"] if "traces" in f["/fit"] else {}
        ids = list(tr.keys()) if patients is None else list(patients)
        order = _strs(f["/fit/patient_id"])
        ids.sort(key=lambda s: order.index(s) if s in order else len(order))
        out = []
        for pid in ids:
            if pid not in tr:
                continue
            g = tr[pid]
            out.append((pid, {k: g[k][()] for k in ("time_s", "sbp_data", "dbp_data", "sbp_model", "dbp_model")}))
        return fit_traces_frame(out)


def read_fit_starts(path):
    """/fit/starts: one row per multistart start (patient_id, cost, status, P_start, P_end, ...)."""
    with _open(path, "/fit") as f:
        g = f["/fit"]
        names, ids = _strs(g["param_names"]), _strs(g["patient_id"])
        if "starts" not in g:
            return fit_starts_frame(names, ids, [], np.zeros((0, len(names))), np.zeros((0, len(names))), [], [], [])
        s = g["starts"]
        return fit_starts_frame(names, ids, s["patient_index"][()], s["start"][()], s["end"][()], s["cost"][()],
                                s["iterations"][()], s["status"][()])


def read_fit_profiles(path):
    """/fit/profiles (with --profile): one row per (patient, param, point): value, chi2."""
    with _open(path, "/fit") as f:
        g = f["/fit"]
        ids = _strs(g["patient_id"])
        prof = {}
        if "profiles" in g:
            for n in _strs(g["param_names"]):
                if n in g["profiles"]:
                    prof[n] = (g["profiles"][n]["value"][()], g["profiles"][n]["chi2"][()])
        return fit_profiles_frame(ids, prof)


def read_fit_correlation(path):
    """/fit/correlation: one row per (patient, param_i, param_j)."""
    with _open(path, "/fit") as f:
        g = f["/fit"]
        return fit_correlation_frame(_strs(g["param_names"]), _strs(g["patient_id"]), g["correlation"][()])


# ---- /study


def study_frame(param_names, output_names, samples, outputs, status, covariates=None):
    """One row per sample: sample, status, the factors, the outputs, then the covariates (age,
    sex as "M"/"F", then the parameters the covariate model set, in name order). A varied sex is
    the design factor "sex" (1 = female, docs/schema.md); with covariates that column is
    sex_code and "sex" holds the letters. A covariate equal to the factor of its name is not
    repeated; one that differs is prefixed "cov_"."""
    samples = np.asarray(samples, dtype=float).reshape(-1, len(param_names))
    outputs = np.asarray(outputs, dtype=float).reshape(-1, len(output_names))
    data = {"sample": np.arange(samples.shape[0]), "status": np.asarray(status, dtype=np.int64)}
    for j, n in enumerate(param_names):
        data[n] = samples[:, j]
    for j, n in enumerate(output_names):
        data[n] = outputs[:, j]
    cov = covariates or {}
    for k in sorted(cov, key=lambda n: ({"age": 0, "sex": 1}.get(n, 2), n)):
        v = cov[k]
        if k == "sex":  # "M"/"F"; the design's code (1 = female) of a varied sex stays as sex_code
            if "sex" in data:
                data["sex_code"] = data.pop("sex")
            data["sex"] = list(v)
        elif k in data:  # a factor of the same name: the covariate column only where it differs
            if not np.array_equal(np.asarray(v, dtype=float), data[k], equal_nan=True):
                data[f"cov_{k}"] = v
        else:
            data[k] = v
    frame = pd.DataFrame(data)
    frame.attrs["param_names"] = list(param_names)
    frame.attrs["output_names"] = list(output_names)
    return frame


def study_indices_frame(param_names, output_names, sobol=None, morris=None):
    """One row per (factor, output) with the Sobol (S1, ST, S1_conf, ST_conf) or Morris
    (mu_star, mu, sigma) indices."""
    P, Q = len(param_names), len(output_names)
    data = {"param": np.repeat(list(param_names), Q), "output": np.tile(list(output_names), P)}
    for block, order in ((sobol or {}, ("S1", "ST", "S1_conf", "ST_conf")), (morris or {}, ("mu_star", "mu", "sigma"))):
        for k in sorted(block, key=lambda n: (order.index(n) if n in order else len(order), n)):
            data[k] = np.asarray(block[k], dtype=float).reshape(P * Q)
    return pd.DataFrame(data)


def read_study(path):
    """/study: one row per sample (see :func:`study_frame`); attrs: model, design, protocol, ..."""
    with _open(path, "/study") as f:
        g = f["/study"]
        cov = None
        if "covariates" in g:
            cov = {k: (_strs(g["covariates"][k]) if k == "sex" else g["covariates"][k][()]) for k in g["covariates"].keys()}
        frame = study_frame(_strs(g["param_names"]), _strs(g["output_names"]), g["samples"][()], g["outputs"][()],
                            g["status"][()], cov)
        frame.attrs.update({k: _attr(g, k) for k in g.attrs.keys()})
        return frame


def read_study_indices(path):
    """/study/sobol or /study/morris: one row per (factor, output); empty without either."""
    with _open(path, "/study") as f:
        g = f["/study"]
        sobol = {k: g["sobol"][k][()] for k in g["sobol"].keys()} if "sobol" in g else None
        morris = {k: g["morris"][k][()] for k in g["morris"].keys()} if "morris" in g else None
        return study_indices_frame(_strs(g["param_names"]), _strs(g["output_names"]), sobol, morris)


# ---- /tune


def read_tune(path):
    """/tune grid: one row per candidate: the grid parameters, the metrics, stable, status,
    message, max_pole_real_per_s. Empty when the config had no [grid]."""
    with _open(path, "/tune") as f:
        g = f["/tune"]
        if "grid" not in g:
            return pd.DataFrame()
        names = _strs(g["param_names"])
        grid = g["grid"][()].reshape(-1, len(names))
        data = {n: grid[:, j] for j, n in enumerate(names)}
        metrics = _strs(g["metric_names"])
        m = g["metrics"][()].reshape(-1, len(metrics))
        for j, n in enumerate(metrics):
            data[n] = m[:, j]
        for k in ("stable", "status", "max_pole_real_per_s"):
            if k in g:
                data[k] = g[k][()]
        if "message" in g:
            data["message"] = _strs(g["message"])
        frame = pd.DataFrame(data)
        frame.attrs.update({k: _attr(g, k) for k in g.attrs.keys()})
        frame.attrs["param_names"], frame.attrs["metric_names"] = names, metrics
        return frame


def read_tune_optimum(path):
    """/tune/optimum as a dict: params {name: value}, metrics {name: value}, constraints (a
    DataFrame), run (a DataFrame time_s, p_ref, p_sa, u) and the attributes; None without one."""
    with _open(path, "/tune") as f:
        g = f["/tune"]
        if "optimum" not in g:
            return None
        o = g["optimum"]
        out = {k: _attr(o, k) for k in o.attrs.keys()}
        out["params"] = dict(zip(_strs(o["param_names"]), o["param_values"][()]))
        out["metrics"] = dict(zip(_strs(g["metric_names"]), o["metrics"][()]))
        if "constraint_names" in o:
            out["constraints"] = pd.DataFrame({
                "name": _strs(o["constraint_names"]), "sense": _strs(o["constraint_sense"]),
                "bound": o["constraint_bounds"][()], "value": o["constraint_values"][()],
                "active": o["active_constraints"][()]})
        if "time_s" in o:
            out["run"] = pd.DataFrame({k: o[k][()] for k in ("time_s", "p_ref", "p_sa", "u") if k in o})
        return out


def read_population(path):
    """/population (cvsid fit --population): a dict of DataFrames — "theta" (population
    parameters: name, kind, param, term, estimate, se, ci95_low, ci95_high; log units), "random"
    (param, omega, omega_se, omega_ci95_low, omega_ci95_high, shrinkage), "patients" (one row
    per patient: patient_id, age, sex, status, message, rmse_mmHg, n_readings and per random
    parameter P: P (individual estimate), P_eta, P_eta_se, P_pop, P_pop_lo, P_pop_hi),
    "readings" (patient_index, kind, time_s, observed, pred, ipred), "iterations" (one row per
    outer iteration: m2ll, wall_s, halvings, extrapolation, newton), "omega" (the random-effect
    covariance matrix, rows and columns named by the random parameters), "correlations" (one row
    per pair: param_a, param_b, correlation, se, ci95_low, ci95_high; se NaN where Omega is
    diagonal there; population_version < 3: none), "selection" and "lrt" (empty without
    --candidates), "scm" (stepwise covariate modelling, one row per tested model: phase, step,
    relation, model, m2ll_reference, m2ll, delta, df, p_value, accepted, usable, message; its
    attrs candidates, base, forward_model, final_model, p_forward, p_backward, models_fitted;
    empty without --scm) — and "attrs" (the group's attributes, sigma_mmHg)."""
    with _open(path, "/population") as f:
        g = f["/population"]
        theta = pd.DataFrame({"name": _strs(g["theta_names"]), "kind": _strs(g["theta_kind"]),
                              "param": _strs(g["theta_param"]), "term": _strs(g["theta_term"]),
                              "estimate": g["theta"][()], "se": g["theta_se"][()],
                              "ci95_low": g["theta_ci95_low"][()], "ci95_high": g["theta_ci95_high"][()]})
        rn = _strs(g["random_names"])
        random = pd.DataFrame({"param": rn, **{k: g[k][()] for k in ("omega", "omega_se", "omega_ci95_low",
                                                                       "omega_ci95_high", "shrinkage")}})
        p = g["patients"]
        patients = pd.DataFrame({"patient_id": _strs(p["patient_id"]), "age": p["age"][()], "sex": _strs(p["sex"]),
                                 "status": p["status"][()], "message": _strs(p["message"]),
                                 "rmse_mmHg": p["rmse_mmHg"][()], "n_readings": p["n_readings"][()]})
        for j, name in enumerate(rn):
            for col, ds in ((name, "individual"), (f"{name}_eta", "eta"), (f"{name}_eta_se", "eta_se"),
                            (f"{name}_pop", "population"), (f"{name}_pop_lo", "population_ci95_low"),
                            (f"{name}_pop_hi", "population_ci95_high")):
                patients[col] = np.atleast_2d(p[ds][()])[:, j] if len(patients) else []
        r = g["readings"]
        readings = pd.DataFrame({"patient_index": r["patient_index"][()], "kind": _strs(r["kind"]),
                                 "time_s": r["time_s"][()], "observed": r["observed"][()], "pred": r["pred"][()],
                                 "ipred": r["ipred"][()]})
        iterations = pd.DataFrame({"m2ll": g["m2ll_trace"][()], "wall_s": g["outer_wall_s"][()],
                                   "halvings": g["step_halvings"][()], "extrapolation": g["step_extrapolation"][()]})
        iterations["newton"] = g["step_newton"][()] if "step_newton" in g else 0
        if "omega_matrix" in g:
            omega = pd.DataFrame(np.atleast_2d(g["omega_matrix"][()]), index=rn, columns=rn)
            cor, cse = np.atleast_2d(g["omega_correlation"][()]), np.atleast_2d(g["omega_correlation_se"][()])
        else:  # version < 3: a diagonal Omega
            omega = pd.DataFrame(np.diag(g["omega"][()] ** 2), index=rn, columns=rn)
            cor, cse = np.eye(len(rn)), np.full((len(rn), len(rn)), np.nan)
        pairs = [(a, b) for a in range(len(rn)) for b in range(a)]
        # Intervals on Fisher's z scale (atanh), as for any correlation, back-transformed.
        z, zse = np.arctanh([cor[a, b] for a, b in pairs]), [cse[a, b] / (1 - cor[a, b] ** 2) for a, b in pairs]
        correlations = pd.DataFrame({"param_a": [rn[a] for a, _ in pairs], "param_b": [rn[b] for _, b in pairs],
                                     "correlation": [cor[a, b] for a, b in pairs], "se": [cse[a, b] for a, b in pairs],
                                     "ci95_low": np.tanh(z - Z95 * np.asarray(zse, dtype=float)),
                                     "ci95_high": np.tanh(z + Z95 * np.asarray(zse, dtype=float))})
        selection, lrt = pd.DataFrame(), pd.DataFrame()
        if "selection" in g:
            s = g["selection"]
            selection = pd.DataFrame({"candidate": _strs(s["candidate"]), "n_params": s["n_params"][()],
                                      "m2ll": s["m2ll"][()], "aic": s["aic"][()], "aicc": s["aicc"][()],
                                      "bic": s["bic"][()], "message": _strs(s["message"])})
            selection.attrs.update({k: _attr(s, k) for k in s.attrs.keys()})
            if "lrt_smaller" in s:
                lrt = pd.DataFrame({"smaller": _strs(s["lrt_smaller"]), "larger": _strs(s["lrt_larger"]),
                                    "df": s["lrt_df"][()], "statistic": s["lrt_statistic"][()],
                                    "p_value": s["lrt_p_value"][()]})
        scm = pd.DataFrame()
        if "scm" in g:
            s = g["scm"]
            scm = pd.DataFrame({"phase": _strs(s["phase"]), "step": s["step"][()], "relation": _strs(s["relation"]),
                                "model": _strs(s["model"]),
                                **{k: s[k][()] for k in ("m2ll_reference", "m2ll", "delta", "df", "p_value")},
                                "accepted": s["accepted"][()].astype(bool), "usable": s["usable"][()].astype(bool),
                                "message": _strs(s["message"])})
            scm.attrs.update({k: _attr(s, k) for k in s.attrs.keys()})
        attrs = {k: _attr(g, k) for k in g.attrs.keys()}
        attrs["sigma_mmHg"], attrs["sigma_se"] = (float(v) for v in g["sigma_mmHg"][()][:2])
        return {"theta": theta, "random": random, "patients": patients, "readings": readings,
                "iterations": iterations, "omega": omega, "correlations": correlations, "selection": selection,
                "lrt": lrt, "scm": scm, "attrs": attrs}


# ---- /record (cvsid import wfdb --signals; cvsid.read_wfdb)


class Recording:
    """A decoded recording: the signals of a signals file's /record group or of cvsid.read_wfdb.

    attrs       record attributes: name, fs_hz (frames per second), n_frames, n_signals, and
                base_time, base_date when the header gives them
    channels    one row per signal k (its index): name, units, fs_hz, samples_per_frame, gain,
                baseline, calibrated, format (the header's signal line; multi-segment: the layout's)
    signals     {fs_hz: DataFrame}: one frame per sampling rate, indexed by time_s (sample i at
                i / fs_hz), one column per signal at that rate (its name; "name#k" when two
                signals share a name), physical units, NaN = invalid sample, gap or null segment
    calibration {k: DataFrame}: one row per stretch of signal k coded with one calibration
                (first_sample, count, gain, baseline, format); digital value =
                round(physical * gain + baseline)
    segments    multi-segment records: one row per segment (name, first_frame, n_frames), else None
    beats       one row per onset-to-onset interval judged on the channel beats.attrs["channel"]:
                onset_s, end_s, sbp_mmHg, dbp_mmHg, sbp_s, dbp_s, verdict ("accepted" or the
                rule that rejected it: clipped, flat, pressure, pulse, hr, jump); None if no
                pressure channel was analysed
    comments, warnings   header comments; reader warnings (checksum mismatches)
    """

    def __init__(self, d):
        self.attrs = dict(d["attrs"])
        rows = []
        for k, s in enumerate(d["signals"]):
            rows.append({"k": k, **{c: s[c] for c in ("name", "units", "fs_hz", "samples_per_frame", "gain", "baseline",
                                                     "calibrated", "format")}})
        cols = ["name", "units", "fs_hz", "samples_per_frame", "gain", "baseline", "calibrated", "format"]
        self.channels = pd.DataFrame(rows, columns=["k"] + cols).set_index("k")
        names = [s["name"] for s in d["signals"]]
        self.column = {k: (n if names.count(n) == 1 else f"{n}#{k}") for k, n in enumerate(names)}
        by_rate = {}
        for k, s in enumerate(d["signals"]):
            by_rate.setdefault(float(s["fs_hz"]), []).append((self.column[k], np.asarray(s["samples"], dtype=float)))
        self.signals = {}
        for fs, cols_ in by_rate.items():
            n = max(len(v) for _, v in cols_)
            frame = pd.DataFrame({c: v for c, v in cols_}, index=pd.Index(np.arange(n) / fs, name="time_s"))
            frame.attrs = {"fs_hz": fs, "units": {c: self.channels.loc[k, "units"] for k, c in self.column.items()
                                                   if c in frame.columns}}
            self.signals[fs] = frame
        self.calibration = {k: pd.DataFrame({c: np.asarray(s["calibration"][c]) for c in
                                             ("first_sample", "count", "gain", "baseline", "format")})
                            for k, s in enumerate(d["signals"])}
        seg = d.get("segments")
        self.segments = None if seg is None else pd.DataFrame({c: list(seg[c]) if c == "name" else np.asarray(seg[c])
                                                               for c in ("name", "first_frame", "n_frames")})
        self.beats = None
        b = d.get("beats")
        if b is not None:
            names_ = list(b["verdict_names"])
            self.beats = pd.DataFrame({c: np.asarray(b[c], dtype=float) for c in
                                       ("onset_s", "end_s", "sbp_mmHg", "dbp_mmHg", "sbp_s", "dbp_s")})
            self.beats["verdict"] = [names_[int(v)] for v in np.asarray(b["verdict"])]
            self.beats.attrs = {k: b[k] for k in ("channel", "signal", "n_onsets", "gaps", "gap_s")}
        self.comments = list(d.get("comments") or [])
        self.warnings = list(d.get("warnings") or [])

    def signal(self, which):
        """Signal k (int) or the signal named `which`, as a Series indexed by time_s."""
        k = which if isinstance(which, (int, np.integer)) else None
        if k is None:
            ks = [i for i, n in self.channels["name"].items() if n == which]
            if not ks:
                raise KeyError(f"record {self.attrs.get('name')}: no signal {which!r} "
                               f"(signals: {', '.join(self.channels['name'])})")
            k = ks[0]
        fs = float(self.channels.loc[k, "fs_hz"])
        return self.signals[fs][self.column[k]]

    def __repr__(self):
        sig = ", ".join(f"{n} ({u}, {fs:g} Hz)" for n, u, fs in
                        zip(self.channels["name"], self.channels["units"], self.channels["fs_hz"]))
        nb = 0 if self.beats is None else int((self.beats["verdict"] == "accepted").sum())
        return (f"Recording({self.attrs.get('name')}: {self.attrs.get('n_frames')} frames at "
                f"{self.attrs.get('fs_hz'):g} Hz; {sig}; {nb} accepted beats)")


def _record_dict(g):
    """The dict cvsid._cvsid.read_wfdb returns, from an open /record group g (h5py)."""
    def ds(path):
        return g[path][()] if path in g else np.zeros(0)

    attrs = {k: _attr(g, k) for k in g.attrs.keys()}
    signals = []
    for k in range(int(attrs.get("n_signals", len(g["signals"])))):
        d = g[f"signals/{k}"]
        s = {c: _attr(d, c) for c in ("name", "units", "fs_hz", "samples_per_frame", "gain", "baseline", "calibrated",
                                      "format")}
        s["samples"] = d[()]
        s["calibration"] = {c: ds(f"calibration/{k}/{c}") for c in ("first_sample", "count", "gain", "baseline", "format")}
        signals.append(s)
    segments = None
    if "segments" in g:
        segments = {"name": _strs(g["segments/name"]), "first_frame": ds("segments/first_frame"),
                    "n_frames": ds("segments/n_frames")}
    beats = None
    if "beats" in g:
        b = g["beats"]
        beats = {k: _attr(b, k) for k in b.attrs.keys()}
        for c in ("onset_s", "end_s", "sbp_mmHg", "dbp_mmHg", "sbp_s", "dbp_s", "verdict"):
            beats[c] = b[c][()]
        beats["verdict_names"] = _strs(b["verdict_names"])
    comments = _strs(g["comments"]) if "comments" in g else []
    return {"attrs": attrs, "signals": signals, "segments": segments, "beats": beats, "comments": comments,
            "warnings": []}


def read_signals(path):
    """The /record group of a signals file (``cvsid import wfdb RECORD --signals OUT.h5``) as a
    :class:`Recording`: the same content cvsid.read_wfdb(RECORD) gives without a file."""
    with _open(path, "/record") as f:
        return Recording(_record_dict(f["/record"]))


def read_population_diagnostics(path):
    """/population/diagnostics (cvsid fit --population; docs/schema.md): a dict of DataFrames —
    "readings" (/population/readings with pred_sim, cwres, iwres, vpc_bin), "patients"
    (patient_id, sex, message, the covariates by name and per random parameter P: P_eta),
    "random" (param, omega, eta_shrinkage_sd, eta_shrinkage_var, omega_rse), "theta" (name,
    estimate, rse), "vpc" (one row per bin: stratum, kind, stage, time_s_low/high/median, n_obs,
    inside90 and for q in p05, p50, p95: obs_q, sim_q_low, sim_q, sim_q_high; empty without
    --vpc), "vpc_replicates" (bin, replicate, p05, p50, p95), "bootstrap" (param, estimate,
    asymptotic_low/high, percentile_low, median, percentile_high; empty without --bootstrap),
    "bootstrap_replicates" (index, converged, m2ll, message and one column per parameter) — and
    "attrs" (the subgroup's attributes; vpc_* and bootstrap_* from their groups)."""
    with _open(path, "/population") as f:
        g = f["/population"]
        if "diagnostics" not in g:
            raise SchemaError(f"{path}: /population has no diagnostics group")
        d = g["diagnostics"]
        r = g["readings"]
        readings = pd.DataFrame({"patient_index": r["patient_index"][()], "kind": _strs(r["kind"]),
                                 "time_s": r["time_s"][()], "observed": r["observed"][()], "pred": r["pred"][()],
                                 "ipred": r["ipred"][()], "pred_sim": d["pred_sim"][()], "cwres": d["cwres"][()],
                                 "iwres": d["iwres"][()], "vpc_bin": d["vpc_bin"][()]})
        p = g["patients"]
        patients = pd.DataFrame({"patient_id": _strs(p["patient_id"]), "sex": _strs(p["sex"]),
                                 "status": p["status"][()], "message": _strs(d["patient_message"])})
        cov = np.atleast_2d(d["covariates"][()]) if len(patients) else np.zeros((0, 0))
        for j, name in enumerate(_strs(d["covariate_names"])):
            patients[name] = cov[:, j]
        rn = _strs(g["random_names"])
        eta = np.atleast_2d(p["eta"][()]) if len(patients) else np.zeros((0, len(rn)))
        for j, name in enumerate(rn):
            patients[f"{name}_eta"] = eta[:, j]
        random = pd.DataFrame({"param": rn, "omega": g["omega"][()], "eta_shrinkage_sd": d["eta_shrinkage_sd"][()],
                               "eta_shrinkage_var": d["eta_shrinkage_var"][()], "omega_rse": d["omega_rse"][()]})
        theta = pd.DataFrame({"name": _strs(g["theta_names"]), "estimate": g["theta"][()], "rse": d["theta_rse"][()]})
        attrs = {k: _attr(d, k) for k in d.attrs.keys()}
        vpc, vpc_reps = pd.DataFrame(), pd.DataFrame()
        if "vpc" in d:
            v = d["vpc"]
            attrs.update({f"vpc_{k}": _attr(v, k) for k in v.attrs.keys()})
            vpc = pd.DataFrame({"stratum": _strs(v["stratum"]), "kind": _strs(v["kind"]), "stage": v["stage"][()],
                                "time_s_low": v["time_s_low"][()], "time_s_high": v["time_s_high"][()],
                                "time_s_median": v["time_s_median"][()], "n_obs": v["n_obs"][()],
                                "inside90": v["inside90"][()]})
            for q, tag in enumerate(("p05", "p50", "p95")):
                vpc[f"obs_{tag}"] = v["observed"][()][:, q]
                vpc[f"sim_{tag}_low"] = v["simulated_low"][()][:, q]
                vpc[f"sim_{tag}"] = v["simulated_median"][()][:, q]
                vpc[f"sim_{tag}_high"] = v["simulated_high"][()][:, q]
            rep = v["replicate"][()]
            nb, nk = rep.shape[0], rep.shape[1]
            vpc_reps = pd.DataFrame({"bin": np.repeat(np.arange(nb), nk), "replicate": np.tile(np.arange(nk), nb),
                                     "p05": rep[:, :, 0].ravel(), "p50": rep[:, :, 1].ravel(),
                                     "p95": rep[:, :, 2].ravel()})
        boot, boot_reps = pd.DataFrame(), pd.DataFrame()
        if "bootstrap" in d:
            b = d["bootstrap"]
            attrs.update({f"bootstrap_{k}": _attr(b, k) for k in b.attrs.keys()})
            names = _strs(b["param_names"])
            boot = pd.DataFrame({"param": names, "estimate": b["estimate"][()],
                                 "asymptotic_low": b["asymptotic_ci95_low"][()],
                                 "asymptotic_high": b["asymptotic_ci95_high"][()],
                                 "percentile_low": b["percentile_ci95_low"][()], "median": b["median"][()],
                                 "percentile_high": b["percentile_ci95_high"][()]})
            est = np.atleast_2d(b["replicate_estimate"][()])
            boot_reps = pd.DataFrame({"index": b["replicate_index"][()], "converged": b["replicate_converged"][()],
                                      "m2ll": b["replicate_m2ll"][()], "message": _strs(b["replicate_message"])})
            for j, name in enumerate(names):
                boot_reps[name] = est[:, j] if len(boot_reps) else []
        return {"readings": readings, "patients": patients, "random": random, "theta": theta, "vpc": vpc,
                "vpc_replicates": vpc_reps, "bootstrap": boot, "bootstrap_replicates": boot_reps, "attrs": attrs}
