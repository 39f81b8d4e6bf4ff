"""The engine from Python: simulations, batches, cohort and population fits and studies run by the C++
libraries (the compiled module cvsid._cvsid), results as numpy arrays and pandas DataFrames.

The keywords are the executable's options (``--until-steady TOL`` is ``until_steady=TOL``,
``--sample-every`` is ``sample_every``, ...; python/README.md). Bad arguments raise
:class:`InputError` (a ValueError) with the engine's one-line message; a failing library call
raises :class:`LibraryError` (a RuntimeError). A numerical failure of one instance or patient is
not an exception: it is that instance's status and message, as in the results files.

The GIL is released while the engine runs. Ctrl-C (SIGINT) during a call raises
KeyboardInterrupt: a single simulation stops within an integrator step, a batch stops its
integrations at once, a cohort fit hands out no further patient and returns when the patients
being fitted are done, a study stops after the current batch of samples (a fit's or study's
rows up to there stay in OUT.part when out= is given); a population fit stops after its current
outer iteration, its checkpoints in OUT.part. Nothing is written when a simulate or
batch call is interrupted.
"""
import os
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import _cvsid
from . import readers

InputError = _cvsid.InputError
LibraryError = _cvsid.LibraryError
__version__ = _cvsid.__version__

MODELS = ("open-loop", "baroreflex", "controller", "closed-loop")
DEFAULT_STEADY_TOL = 1e-3  # mmHg, ml/s: `cvsid simulate --until-steady` without a value


def _command(name, **kw):
    """How the call is recorded in a results file's root attribute command_line."""
    shown = ", ".join(f"{k}={v!r}" for k, v in kw.items() if v is not None and not isinstance(v, (pd.DataFrame, list, dict, np.ndarray)))
    return f"cvsid.{name}({shown})"


def params(model):
    """The parameter table of a model (docs/model.md): a DataFrame indexed by name with the
    columns unit, default, rule (the validity rule), fit_lower, fit_upper (the default fit
    bounds, default / 10 and default * 10) and description."""
    t = _cvsid.param_table(model)
    frame = pd.DataFrame({k: t[k] for k in ("name", "unit", "default", "rule", "fit_lower", "fit_upper", "description")})
    return frame.set_index("name")


def _columns(obj, names, what):
    """Arrays of the columns `names` from a DataFrame, a dict of arrays or a tuple/list of arrays."""
    if isinstance(obj, pd.DataFrame):
        missing = [n for n in names if n not in obj.columns]
        if missing:
            raise InputError(f"{what}: missing column(s) {', '.join(missing)} (need {', '.join(names)})")
        return [obj[n].to_numpy(dtype=float) for n in names]
    if isinstance(obj, dict):
        missing = [n for n in names if n not in obj]
        if missing:
            raise InputError(f"{what}: missing key(s) {', '.join(missing)} (need {', '.join(names)})")
        return [np.asarray(obj[n], dtype=float) for n in names]
    if isinstance(obj, (tuple, list)) and len(obj) == len(names):
        return [np.asarray(v, dtype=float) for v in obj]
    raise InputError(f"{what}: expected a DataFrame or dict with columns {', '.join(names)}, or {len(names)} arrays")


def _inputs(inputs):
    if inputs is None:
        return None, None, None
    t, hr, w = _columns(inputs, ("time_s", "hr_bpm", "workload"), "inputs")
    return t.tolist(), hr.tolist(), w.tolist()


def parameter_set(model, name):
    """Every parameter of ``model`` with the named parameter set applied (docs/model.md
    "Parameter sets"), e.g. ``parameter_set("closed-loop", "legacy-exercise")``: a dict
    {name: value}, the same values ``--parameter-set NAME`` starts from."""
    return dict(_cvsid.parameter_set(model, name))


def _params(p, model=None, set_name=None):
    """The assignments to send: the named set's values (if any), then ``p`` over them."""
    if p is None:
        p = {}
    if isinstance(p, pd.Series):
        p = p.to_dict()
    if not isinstance(p, dict):
        raise InputError("params: expected a dict {name: value} of docs/model.md parameters")
    base = parameter_set(model, set_name) if set_name else {}
    return {**base, **{str(k): v for k, v in p.items()}}


def _steady(until_steady):
    if until_steady is None or until_steady is False:
        return None
    if until_steady is True:
        return DEFAULT_STEADY_TOL
    return float(until_steady)


@dataclass
class Simulation:
    """One simulated instance (the /simulation group): arrays and their DataFrames."""

    model: str
    time_s: np.ndarray           # (T) s, the sampled window
    state_names: list
    states: np.ndarray           # (T, n) SI units
    observables: dict            # name -> (T) array, units from the name (docs/schema.md)
    reading_time_s: np.ndarray   # (R) s
    readings: dict               # sbp_ao, dbp_ao, map_ao, sbp_sa, ... -> (R) mmHg
    status: int = 0
    message: str = ""
    steps: int = 0
    steady: bool = False
    steady_change: float = float("nan")
    beats: int = 0

    @property
    def ok(self):
        return self.status == 0

    def _attrs(self):
        return {"model": self.model, "status": self.status, "message": self.message, "steps": self.steps,
                "steady": self.steady, "beats": self.beats}

    @property
    def trajectory(self):
        """The sampled observables: a DataFrame indexed by time_s (as :func:`cvsid.read_simulation`),
        attrs model, status, message, steps, steady, beats."""
        frame = pd.DataFrame(self.observables, index=pd.Index(self.time_s, name="time_s"))
        frame.attrs = self._attrs()
        return frame

    @property
    def beat_readings(self):
        """The beat-wise readings, one row per reading (as :func:`cvsid.read_simulation_readings`)."""
        frame = pd.DataFrame({"reading_time_s": self.reading_time_s, **self.readings})
        frame.attrs = self._attrs()
        return frame


def simulate(model, params=None, *, protocol=None, inputs=None, valves=None, beats=None, duration=None,
             until_steady=None, max_beats=None, record_beats=None, sample_every=None, reading_every=None,
             rtol=1e-6, atol=1e-6, integrator=None, out=None, force=False, parameter_set=None):
    """One instance of model A (``"open-loop"``), C (``"controller"``) or D (``"closed-loop"``),
    as ``cvsid simulate``.

    params: {name: value} in docs/model.md units. Model D: ``protocol`` ("rest", "walk", "run",
    "bruce") or ``inputs`` (a DataFrame or dict with time_s, hr_bpm, workload), readings every
    ``reading_every`` s (default 5), samples every ``sample_every`` s (default 0.01), ``duration``
    cuts the protocol. Model A: ``beats`` (default 40), ``duration`` or ``until_steady`` (True or
    a tolerance; ``max_beats`` default 2000), the last ``record_beats`` beats (default 3; 0 = all)
    sampled every ``sample_every`` s (default 0.001), ``valves`` "timed" or "pressure". Model C:
    ``inputs`` the reference (time_s, p_ref_mmHg), sampled every ``sample_every`` s (default 1),
    ``duration`` from its first time (default: to its end).
    integrator: None (default: "lanes", the fit kernel, for model D; "cvodes" otherwise), "lanes"
    (model D only), "cvodes" or "batch" (RODAS4). out: also write the /simulation file the
    executable writes for the same settings. parameter_set: named defaults ``params`` start from
    (docs/model.md "Parameter sets"; model D: "legacy-exercise"). Model D's readings include the
    beat-wise sv (ml), co (l/min) and svr (mmHg s/ml). Returns a :class:`Simulation`.
    """
    t = hr = w = rt = pref = None
    if model == "controller" and inputs is not None:
        rt, pref = (v.tolist() for v in _columns(inputs, ("time_s", "p_ref_mmHg"), "inputs"))
    else:
        t, hr, w = _inputs(inputs)
    d = _cvsid.simulate(model, _params(params, model, parameter_set), t, hr, w, protocol or "", valves or "", beats, duration,
                        _steady(until_steady), max_beats, record_beats, sample_every, reading_every, float(rtol),
                        float(atol), integrator or "", os.fspath(out) if out else "", bool(force),
                        _command("simulate", model=model, protocol=protocol, beats=beats, duration=duration,
                                 until_steady=until_steady, integrator=integrator), rt, pref)
    return Simulation(model=model, time_s=d["time_s"], state_names=list(d["state_names"]), states=d["states"],
                      observables=dict(d["observables"]), reading_time_s=d["reading_time_s"],
                      readings=dict(d["readings"]), status=d["status"], message=d["message"], steps=d["steps"],
                      steady=bool(d["steady"]), steady_change=d["steady_change"], beats=d["beats"])


@dataclass
class Batch:
    """Many simulated instances (the /batch group)."""

    model: str
    table: pd.DataFrame          # one row per instance (as cvsid.read_batch)
    reading_time_s: np.ndarray   # (R) s
    readings_arrays: dict        # name -> (N, R) mmHg

    @property
    def readings(self):
        """One row per (instance, reading time), as :func:`cvsid.read_batch_readings`."""
        return readers.batch_readings_frame(self.table["instance_id"], self.reading_time_s, self.readings_arrays)


def simulate_batch(model, params_table, *, params=None, protocol=None, inputs=None, valves=None, beats=None,
                   duration=None, sample_every=None, rtol=1e-6, atol=1e-6, integrator=None, threads=1, out=None,
                   force=False, parameter_set=None):
    """Many instances at once, as ``cvsid simulate --batch``: one row of ``params_table`` (a
    DataFrame or dict of columns) per instance, with an optional column instance_id (default the
    1-based row number) and any docs/model.md parameter names; absent parameters keep the base
    values (defaults and ``params``). integrator "lanes" (the fit kernel, closed-loop only and its
    default: consecutive rows share a pack of SIMD lanes), "batch" (RODAS4 on SIMD lanes, the
    open-loop default) or "cvodes", on ``threads`` threads; readings every ``sample_every`` s (default every base beat;
    closed-loop 5 s). parameter_set: named defaults the base starts from (as :func:`simulate`).
    Returns a :class:`Batch`; out: also write /batch."""
    frame = pd.DataFrame(params_table) if isinstance(params_table, dict) else params_table
    if not isinstance(frame, pd.DataFrame):
        raise InputError("params_table: expected a DataFrame or dict of columns (instance_id, parameter names)")
    if "instance_id" in frame.columns:
        ids = [str(v) for v in frame["instance_id"]]
        cols = [c for c in frame.columns if c != "instance_id"]
    else:
        ids = [str(i + 1) for i in range(len(frame))]
        cols = list(frame.columns)
    values = frame[cols].to_numpy(dtype=float).reshape(-1).tolist() if cols else []
    t, hr, w = _inputs(inputs)
    d = _cvsid.simulate_batch(model, ids, [str(c) for c in cols], values, _params(params, model, parameter_set), t, hr, w, protocol or "",
                              valves or "", beats, duration, sample_every, float(rtol), float(atol), integrator or "",
                              int(threads), os.fspath(out) if out else "", bool(force),
                              _command("simulate_batch", model=model, protocol=protocol, integrator=integrator))
    table = readers.batch_frame(d["instance_id"], d["status"], d["message"], d["steps"], d["param_names"], d["params"])
    return Batch(model=model, table=table, reading_time_s=d["reading_time_s"], readings_arrays=dict(d["readings"]))


def load_cohort(manifest):
    """A cohort manifest (data/README.md) and its patients' files as in-memory data: a list of
    dicts (patient_id, age, sex, site, sigma_mmHg, inputs and measurements DataFrames) that
    :func:`fit` takes as ``patients``. Reads with pandas; the engine checks the values when fitting."""
    m = pd.read_csv(manifest, comment="#", dtype={"patient_id": str, "sex": str, "site": str})
    base = os.path.dirname(os.path.abspath(manifest))
    out = []
    for _, row in m.iterrows():
        sigma = row["sigma_mmHg"] if "sigma_mmHg" in m.columns else float("nan")
        out.append({
            "patient_id": row["patient_id"], "age": float(row["age"]), "sex": row["sex"], "site": row["site"],
            "sigma_mmHg": float(sigma) if pd.notna(sigma) else float("nan"),
            "inputs": pd.read_csv(os.path.join(base, row["inputs"]), comment="#"),
            "measurements": pd.read_csv(os.path.join(base, row["measurements"]), comment="#"),
        })
    return out


def _patient(p):
    if not isinstance(p, dict) or "patient_id" not in p:
        raise InputError("patients: each patient is a dict with patient_id, inputs, measurements (age, sex, site, sigma_mmHg optional)")
    t, hr, w = _columns(p.get("inputs"), ("time_s", "hr_bpm", "workload"), f"patient {p['patient_id']}: inputs")
    mt, sbp, dbp = _columns(p.get("measurements"), ("time_s", "sbp_mmHg", "dbp_mmHg"), f"patient {p['patient_id']}: measurements")
    sigma = p.get("sigma_mmHg", float("nan"))
    return {"patient_id": str(p["patient_id"]), "age": float(p.get("age", 40.0)), "sex": str(p.get("sex", "M")),
            "site": str(p.get("site", "ao")), "sigma_mmHg": float("nan") if sigma is None else float(sigma),
            "time_s": t.tolist(), "hr_bpm": hr.tolist(), "workload": w.tolist(), "m_time_s": mt.tolist(),
            "sbp_mmHg": sbp.tolist(), "dbp_mmHg": dbp.tolist()}


@dataclass
class Fit:
    """A cohort fit (the /fit group): frames as the readers give them for a /fit file."""

    model: str
    param_names: list
    table: pd.DataFrame          # one row per patient (cvsid.read_fit)
    traces: pd.DataFrame         # one row per (patient, reading) (cvsid.read_fit_traces)
    starts: pd.DataFrame         # one row per start (cvsid.read_fit_starts)
    profiles: pd.DataFrame       # one row per profile point (cvsid.read_fit_profiles)
    correlation: pd.DataFrame    # one row per (patient, parameter pair) (cvsid.read_fit_correlation)
    covariance: np.ndarray       # (N, P, P)


def fit(cohort=None, *, patients=None, free, model="closed-loop", params=None, bounds=None, sigma=0.0, until=None,
        multistart=1, global_search=False, profile=False, max_iterations=50, function_tolerance=0.0,
        parameter_tolerance=1e-4, site=None, integrator=None, rtol=None, atol=None, sens_errcon="on",
        trial_runs="plain", threads=1, out=None, force=False, parameter_set=None):
    """Fits the free parameters of every patient, as ``cvsid fit``.

    cohort: a manifest path (data/README.md); or patients: in-memory data (a list of dicts with
    patient_id, age, sex, site, optional sigma_mmHg, inputs (time_s, hr_bpm, workload) and
    measurements (time_s, sbp_mmHg, dbp_mmHg; NaN = not measured), e.g. from
    :func:`load_cohort`). free: parameter names (list or "K2,T1,T2"); bounds: {name: (low,
    high)}; until: fit readings up to this time (s). The other keywords are ``cvsid fit``'s
    options; parameter_set: named defaults ``params`` start from, which also set the default
    bounds (as ``--parameter-set``). Returns a :class:`Fit`; out: also write /fit (as OUT.part until complete), with the
    executable's configuration and hashes: ``cvsid fit --resume`` with the same settings
    continues an interrupted one.
    """
    if isinstance(free, str):
        free = [s for s in free.split(",") if s]
    mem = [_patient(p) for p in patients] if patients is not None else []
    d = _cvsid.fit(model, os.fspath(cohort) if cohort else "", mem, list(free), _params(params),
                   {str(k): (float(v[0]), float(v[1])) for k, v in (bounds or {}).items()}, float(sigma),
                   float("inf") if until is None else float(until), int(multistart), bool(global_search),
                   bool(profile), int(max_iterations), float(function_tolerance), float(parameter_tolerance),
                   site or "", integrator or "", rtol, atol, str(sens_errcon), str(trial_runs), int(threads),
                   os.fspath(out) if out else "", bool(force),
                   _command("fit", cohort=os.fspath(cohort) if cohort else None, model=model, free=",".join(free),
                            until=until, multistart=multistart, profile=profile or None),
                   parameter_set or "")
    names, ids, rs = list(d["param_names"]), list(d["patient_id"]), d["results"]
    P = len(names)
    stack = lambda k: np.array([r[k] for r in rs], dtype=float).reshape(len(rs), P)  # noqa: E731
    table = readers.fit_frame(names, ids, d["age"], d["sex"], [r["status"] for r in rs], [r["message"] for r in rs],
                              stack("estimate"), stack("std_error"), stack("ci95_low"), stack("ci95_high"),
                              np.array([r["identifiable"] for r in rs]).reshape(len(rs), P),
                              {k: np.array([r[k] for r in rs]) for k in ("cost", "rmse_mmHg", "iterations",
                                                                          "n_simulations", "wall_s")})
    table.attrs.update({"model": model})
    traces = readers.fit_traces_frame([(pid, {"time_s": r["time_s"], "sbp_data": r["sbp_data"],
                                              "dbp_data": r["dbp_data"], "sbp_model": r["sbp_model"],
                                              "dbp_model": r["dbp_model"]}) for pid, r in zip(ids, rs)])
    s_idx, s_start, s_end, s_cost, s_it, s_st = [], [], [], [], [], []
    for i, r in enumerate(rs):
        for s in r["starts"]:
            s_idx.append(i), s_start.append(s["start"]), s_end.append(s["end"])
            s_cost.append(s["cost"]), s_it.append(s["iterations"]), s_st.append(s["status"])
    starts = readers.fit_starts_frame(names, ids, s_idx, np.array(s_start).reshape(-1, P),
                                      np.array(s_end).reshape(-1, P), s_cost, s_it, s_st)
    prof = {}
    if profile:
        for j, n in enumerate(names):
            prof[n] = (np.array([r["profile_value"][j] for r in rs]), np.array([r["profile_chi2"][j] for r in rs]))
    corr = np.array([r["correlation"] for r in rs]).reshape(len(rs), P, P)
    return Fit(model=model, param_names=names, table=table, traces=traces, starts=starts,
               profiles=readers.fit_profiles_frame(ids, prof), correlation=readers.fit_correlation_frame(names, ids, corr),
               covariance=np.array([r["covariance"] for r in rs]).reshape(len(rs), P, P))


@dataclass
class Population:
    """A population fit (the /population group): the file and its frames as the readers give them."""

    path: str                    # the results file (out=, or None when written to a temporary file)
    config: str                  # the resolved configuration (fit.toml; `cvsid fit --config` reruns it)
    population: dict             # cvsid.read_population: theta, random, patients, readings, ...
    diagnostics: dict            # cvsid.read_population_diagnostics: GOF, shrinkage, VPC, bootstrap


def _joined(v, sep):
    """A list of names (or a string as given) in the executable's grammar."""
    if v is None:
        return ""
    return v if isinstance(v, str) else sep.join(str(x) for x in v)


def fit_population(cohort, *, random=None, fixed=None, covariates=None, candidates=None, scm=None, omega="diagonal",
                   laplace_check=False, predict_from=None, model="closed-loop", params=None, parameter_set=None,
                   bounds=None,
                   site=None, sigma=0.0, until=None, integrator=None, rtol=None, atol=None, vpc=0, vpc_strata=None,
                   vpc_bins="reading", bootstrap=0, seed=1, threads=1, out=None, force=False, resume=False,
                   progress=False):
    """A population (mixed-effects, FOCE-I) fit of a cohort, as ``cvsid fit --population``.

    cohort: a manifest path (data/README.md). random, fixed: parameter names (list or "K2,k_w");
    covariates: the covariate rules ("K2: age, sex; k_w: age" or a list of rules); candidates:
    free sets (list or "K2,k_v; K2 | k_w"); scm: candidate relations of stepwise covariate
    modelling on top of covariates ("K2: age, sex; k_w: age" or a list of rules; every tested model
    in ``population["scm"]``); bounds: {name: (low, high)} of the individual values;
    predict_from: an earlier population fit's file whose values this cohort is evaluated at
    without refitting them (``--predict-from``).
    The other keywords are the executable's options (``--vpc-strata`` is ``vpc_strata``, ...).
    Returns a :class:`Population`; out: where /population is written (as OUT.part until
    complete, with the executable's configuration and hashes, so ``cvsid fit --population
    --resume`` continues it and resume=True continues one the executable left); without out a
    temporary file is read and removed. progress: the executable's progress lines on stderr.
    """
    import tempfile
    tmp = None if out else tempfile.TemporaryDirectory(prefix="cvsid_population_")
    path = os.fspath(out) if out else os.path.join(tmp.name, "population.h5")
    try:
        kw = {"model": model, "cohort": os.fspath(cohort), "random": _joined(random, ","), "fixed": _joined(fixed, ","),
              "covariates": _joined(covariates, "; "), "candidates": _joined(candidates, "; "),
              "scm": _joined(scm, "; "), "omega": omega, "laplace_check": bool(laplace_check),
              "predict_from": os.fspath(predict_from) if predict_from else "", "params": _params(params),
              "parameter_set": parameter_set or "",
              "bounds": {str(k): (float(v[0]), float(v[1])) for k, v in (bounds or {}).items()}, "site": site or "",
              "sigma": float(sigma), "until": float("inf") if until is None else float(until),
              "integrator": integrator or "", "rtol": rtol, "atol": atol, "vpc": int(vpc),
              "vpc_strata": vpc_strata or "", "vpc_bins": str(vpc_bins), "bootstrap": int(bootstrap), "seed": int(seed),
              "threads": int(threads), "out": path, "force": bool(force), "resume": bool(resume),
              "progress": bool(progress),
              "command": _command("fit_population", cohort=os.fspath(cohort), random=_joined(random, ",") or None,
                                  candidates=_joined(candidates, "; ") or None, scm=_joined(scm, "; ") or None)}
        d = _cvsid.fit_population(kw)
        return Population(path=path if out else None, config=d["config"], population=readers.read_population(path),
                          diagnostics=readers.read_population_diagnostics(path))
    finally:
        if tmp is not None:
            tmp.cleanup()


@dataclass
class Study:
    """A parameter study (the /study group)."""

    model: str
    design: str
    config: str                  # the resolved configuration (TOML)
    table: pd.DataFrame          # one row per sample (cvsid.read_study)
    indices: pd.DataFrame        # Sobol / Morris indices (cvsid.read_study_indices)


def study(config=None, *, text=None, out=None, force=False, threads=1, batch=0):
    """A parameter study, as ``cvsid study``: config, a study TOML file (studies/README.md), or
    text, its content (relative paths from the current directory). threads: worker threads;
    batch: samples per committed batch (0: the executable's default; changes no result).
    Returns a :class:`Study`; out: also write /study (as OUT.part, batch by batch)."""
    d = _cvsid.study(os.fspath(config) if config else "", text or "", os.fspath(out) if out else "", bool(force),
                     int(threads), int(batch), _command("study", config=os.fspath(config) if config else None))
    cov = None
    if "covariates" in d:
        cov = {k: (list(v) if k == "sex" else np.asarray(v)) for k, v in d["covariates"].items()}
    table = readers.study_frame(list(d["param_names"]), list(d["output_names"]), d["samples"], d["outputs"],
                                d["status"], cov)
    table.attrs.update({"model": d["model"], "design": d["design"], "protocol": d["protocol"]})
    indices = readers.study_indices_frame(list(d["param_names"]), list(d["output_names"]),
                                          dict(d["sobol"]) if "sobol" in d else None,
                                          dict(d["morris"]) if "morris" in d else None)
    return Study(model=d["model"], design=d["design"], config=d["config"], table=table, indices=indices)



def read_wfdb(record, *, channel=None, beats=True, verify_checksums=True, quality=None):
    """A WFDB record ("dir/name", or "dir/name.hea"; multi-segment records included) decoded by
    the reader of ``cvsid import wfdb``, as a :class:`cvsid.Recording` (signals per rate indexed
    by time in s, physical units, NaN = invalid sample, gap or null segment), without writing a
    file: the same content as ``cvsid.read_signals`` of ``cvsid import wfdb RECORD --signals F.h5``.

    beats: detect the beats of the pressure channel (``channel``, or the first of ABP, ART, ...
    in mmHg; none found = no beats) with the quality rules of ``cvsid import wfdb``: their defaults,
    or ``quality={"min_pulse": 10, "max_hr": 200, ...}`` with each option's name (``--min-pulse``
    is ``min_pulse``); checksum mismatches are in ``Recording.warnings``."""
    return readers.Recording(_cvsid.read_wfdb(os.fspath(record), channel or "", bool(beats), bool(verify_checksums),
                                              dict(quality or {})))
