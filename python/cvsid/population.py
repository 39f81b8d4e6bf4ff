"""Figures of a population fit (/population, docs/schema.md), as functions of the frames
cvsid.readers.read_population returns; each returns a list of (file name, figure):

    pop = cvsid.readers.read_population("pop.h5")
    for name, fig in cvsid.population.vs_age(pop["patients"]):
        fig.savefig(name)

vs_age          individual (empirical-Bayes) estimates against age, men and women apart, with the
                population curve (the typical value for the covariates) and its 95 % band
obs_vs_pred     observed readings against the population (eta = 0) and individual predictions
residuals_vs_age  individual residuals (observed - individual prediction) against age
"""
import matplotlib.pyplot as plt
import numpy as np

from .plots import SEX_COLOUR, safe

_SEXES = (("M", "men"), ("F", "women"))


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
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        out.append((f"population_{safe(p)}_vs_age.png", fig))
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
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("observed (mmHg)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return [("population_obs_vs_pred.png", fig)]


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
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return [("population_residuals_vs_age.png", fig)]


def figures(pop):
    """Every figure of read_population's frames."""
    return vs_age(pop["patients"]) + obs_vs_pred(pop["readings"]) + residuals_vs_age(pop["readings"], pop["patients"])
