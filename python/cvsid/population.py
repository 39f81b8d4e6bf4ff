"""Figures of a population fit (/population, docs/schema.md), as functions of the frames
cvsid.readers.read_population returns; each returns a list of (file name, figure):

    pop = cvsid.readers.read_population("pop.h5")
    for name, fig in cvsid.population.vs_age(pop["patients"]):
        fig.savefig(name)

vs_age          individual (empirical-Bayes) estimates against age, men and women apart, with the
                population curve (the typical value for the covariates) and its 95 % band
obs_vs_pred     observed readings against the population (eta = 0) and individual predictions
residuals_vs_age  individual residuals (observed - individual prediction) against age

and of cvsid.readers.read_population_diagnostics (/population/diagnostics):

vpc             visual predictive check: observed 5th/50th/95th percentiles per bin against the
                simulated ones' 95 % bands, one figure per stratum and reading kind
cwres           conditional weighted residuals against the model's PRED and against time
eta_qq          empirical-Bayes etas against normal quantiles (QQ plot), one panel per parameter
eta_vs_covariates  each eta against each covariate
bootstrap       asymptotic and bootstrap percentile 95 % intervals side by side
"""
from statistics import NormalDist

import matplotlib.pyplot as plt
import numpy as np

from .plots import SEX_COLOUR, safe

_SEXES = (("M", "men"), ("F", "women"))


def _finish(fig, axes, name, legend=8):
    """Grids every panel, a legend on the first (fontsize legend; None: none), tight layout."""
    for ax in axes:
        ax.grid(alpha=0.3)
    if legend:
        axes[0].legend(fontsize=legend)
    fig.tight_layout()
    return name, fig


def vs_age(patients):
    """patients: read_population(...)["patients"] (columns age, sex, status and, per random
    parameter P, P, P_pop, P_pop_lo, P_pop_hi)."""
    out = []
    used = patients["status"].to_numpy() < 2
    for p in [c[:-4] for c in patients.columns if c.endswith("_pop")]:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for code, name in _SEXES:
            m = used & (patients["sex"].to_numpy() == code)
            if not m.any():
                continue
            d = patients[m].sort_values("age")
            c = SEX_COLOUR[code]
            ax.plot(d["age"], d[p], "o", ms=4, color=c, alpha=0.7, label=f"{name}: individual (n = {int(m.sum())})")
            ax.plot(d["age"], d[f"{p}_pop"], "-", color=c, lw=1.8, label=f"{name}: population")
            ax.fill_between(d["age"], d[f"{p}_pop_lo"], d[f"{p}_pop_hi"], color=c, alpha=0.15, lw=0)
        ax.set_yscale("log")
        ax.set_xlabel("age (years)")
        ax.set_ylabel(p)
        ax.set_title(f"Population fit: {p} vs age by sex (curve: typical value, band: 95 % CI)")
        out.append(_finish(fig, [ax], f"population_{safe(p)}_vs_age.png"))
    return out


def obs_vs_pred(readings):
    """readings: read_population(...)["readings"] (observed, pred, ipred, kind)."""
    if readings.empty:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), sharey=True)
    lo = np.nanmin(readings[["observed", "pred", "ipred"]].to_numpy())
    hi = np.nanmax(readings[["observed", "pred", "ipred"]].to_numpy())
    for ax, col, title in ((axes[0], "pred", "population prediction"), (axes[1], "ipred", "individual prediction")):
        for kind, colour in (("SBP", "tab:red"), ("DBP", "tab:blue")):
            d = readings[readings["kind"] == kind]
            ax.plot(d[col], d["observed"], "o", ms=3, alpha=0.6, color=colour, label=kind)
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel(f"{title} (mmHg)")
        ax.set_title(f"observed vs {title}")
    axes[0].set_ylabel("observed (mmHg)")
    return [_finish(fig, axes, "population_obs_vs_pred.png")]


def residuals_vs_age(readings, patients):
    """Observed - individual prediction against the patient's age, SBP and DBP apart."""
    if readings.empty:
        return []
    age = patients["age"].to_numpy()[readings["patient_index"].to_numpy()]
    res = (readings["observed"] - readings["ipred"]).to_numpy()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for kind, colour in (("SBP", "tab:red"), ("DBP", "tab:blue")):
        m = (readings["kind"] == kind).to_numpy()
        ax.plot(age[m], res[m], "o", ms=3, alpha=0.6, color=colour, label=kind)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("age (years)")
    ax.set_ylabel("observed - individual prediction (mmHg)")
    ax.set_title("Population fit: residuals vs age")
    return [_finish(fig, [ax], "population_residuals_vs_age.png")]


_Q = ("p05", "p50", "p95")


def vpc(diag):
    """diag: read_population_diagnostics(...). Per stratum and kind: observed percentiles (points
    and lines) over the bands of the simulated percentiles (shaded), against the bins' median time."""
    v = diag["vpc"]
    if v.empty:
        return []
    out = []
    cov = diag["attrs"].get("vpc_coverage90", float("nan"))
    for (stratum, kind), d in v.groupby(["stratum", "kind"], sort=True):
        d = d.sort_values("stage")
        fig, ax = plt.subplots(figsize=(7, 4.5))
        x = d["time_s_median"].to_numpy()
        for tag in _Q:  # the outer percentiles blue, the median red; one legend entry each
            colour = "tab:red" if tag == "p50" else "tab:blue"
            what = "median" if tag == "p50" else "5th / 95th percentile"
            first = tag != "p95"
            ax.fill_between(x, d[f"sim_{tag}_low"], d[f"sim_{tag}_high"], color=colour, alpha=0.2, lw=0,
                            label=f"simulated {what}: 95 % band" if first else None)
            ax.plot(x, d[f"sim_{tag}"], "--", color=colour, lw=1, label=f"simulated {what}" if first else None)
            ax.plot(x, d[f"obs_{tag}"], "o-", color=colour, ms=4, lw=1.5, label=f"observed {what}" if first else None)
        ax.set_xlabel("time (s), median of the bin")
        ax.set_ylabel(f"{kind} (mmHg)")
        ax.set_title(f"VPC, {kind}, stratum {stratum} ({diag['attrs'].get('vpc_replicates', '?')} replicates; "
                     f"90 % intervals cover {100 * cov:.1f} % overall)", fontsize=9)
        out.append(_finish(fig, [ax], f"population_vpc_{safe(stratum)}_{kind}.png", legend=7))
    return out


def cwres(diag):
    """CWRES against the model's PRED (f at the typical values) and against time."""
    r = diag["readings"]
    if r.empty:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    for ax, col, xlabel in ((axes[0], "pred_sim", "PRED (mmHg)"), (axes[1], "time_s", "time (s)")):
        for kind, colour in (("SBP", "tab:red"), ("DBP", "tab:blue")):
            d = r[r["kind"] == kind]
            ax.plot(d[col], d["cwres"], "o", ms=3, alpha=0.6, color=colour, label=kind)
        for y in (-1.96, 0, 1.96):
            ax.axhline(y, color="k", lw=0.8 if y == 0 else 0.5, ls="-" if y == 0 else ":")
        ax.set_xlabel(xlabel)
        ax.set_title(f"CWRES vs {xlabel.split(' ')[0]}")
    axes[0].set_ylabel("CWRES")
    return [_finish(fig, axes, "population_cwres.png")]


def _etas(diag):
    p = diag["patients"]
    return p[p["status"].to_numpy() < 2], [c[:-4] for c in p.columns if c.endswith("_eta")]


def eta_qq(diag):
    """Sorted etas against standard normal quantiles (Blom positions), with the line omega x."""
    p, params = _etas(diag)
    if not params or p.empty:
        return []
    omega = dict(zip(diag["random"]["param"], diag["random"]["omega"]))
    fig, axes = plt.subplots(1, len(params), figsize=(4.2 * len(params), 4), squeeze=False)
    for ax, name in zip(axes[0], params):
        e = np.sort(p[f"{name}_eta"].dropna().to_numpy())
        n = len(e)
        z = np.array([NormalDist().inv_cdf((k + 1 - 0.375) / (n + 0.25)) for k in range(n)])
        ax.plot(z, e, "o", ms=3)
        ax.plot(z, omega[name] * z, "k--", lw=0.8, label=f"N(0, omega = {omega[name]:.3g})")
        ax.set_xlabel("standard normal quantile")
        ax.set_ylabel(f"eta {name}")
        ax.set_title(f"eta QQ: {name}")
        ax.legend(fontsize=8)
    return [_finish(fig, axes[0], "population_eta_qq.png", legend=None)]


def eta_vs_covariates(diag):
    """Each eta against each covariate (sex_female as 0/1)."""
    p, params = _etas(diag)
    covs = [c for c in p.columns if c not in ("patient_id", "sex", "status", "message") and not c.endswith("_eta")]
    if not params or not covs or p.empty:
        return []
    fig, axes = plt.subplots(len(params), len(covs), figsize=(3.6 * len(covs), 3.2 * len(params)), squeeze=False)
    for i, name in enumerate(params):
        for j, c in enumerate(covs):
            ax = axes[i][j]
            ax.plot(p[c], p[f"{name}_eta"], "o", ms=3, alpha=0.7)
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xlabel(c)
            ax.set_ylabel(f"eta {name}")
    fig.suptitle("Population fit: eta vs covariates")
    return [_finish(fig, axes.ravel(), "population_eta_vs_covariates.png", legend=None)]


def bootstrap(diag):
    """Per parameter the asymptotic and the bootstrap percentile 95 % interval around the estimate."""
    b = diag["bootstrap"]
    if b.empty:
        return []
    fig, ax = plt.subplots(figsize=(7, 0.6 * len(b) + 1.6))
    y = np.arange(len(b))
    # centred on the estimate and scaled by the asymptotic half-width, so parameters share an axis
    half = (b["asymptotic_high"] - b["asymptotic_low"]).to_numpy() / 2
    half = np.where(half > 0, half, 1.0)
    est = b["estimate"].to_numpy()
    for off, lo, hi, colour, name in ((-0.15, "asymptotic_low", "asymptotic_high", "tab:blue", "asymptotic"),
                                      (0.15, "percentile_low", "percentile_high", "tab:red", "bootstrap percentile")):
        ax.hlines(y + off, (b[lo] - est) / half, (b[hi] - est) / half, color=colour, lw=3, label=f"{name} 95 %")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y, b["param"])
    ax.set_xlabel("(value - estimate) / asymptotic half-width")
    ax.set_title(f"Population fit: 95 % intervals ({diag['attrs'].get('bootstrap_n_used', '?')} converged replicates)")
    return [_finish(fig, [ax], "population_bootstrap.png")]


def diagnostic_figures(diag):
    """Every figure of read_population_diagnostics' frames."""
    return vpc(diag) + cwres(diag) + eta_qq(diag) + eta_vs_covariates(diag) + bootstrap(diag)


def figures(pop, diag=None):
    """Every figure of read_population's frames (and of read_population_diagnostics', if given)."""
    out = vs_age(pop["patients"]) + obs_vs_pred(pop["readings"]) + residuals_vs_age(pop["readings"], pop["patients"])
    return out + (diagnostic_figures(diag) if diag is not None else [])
