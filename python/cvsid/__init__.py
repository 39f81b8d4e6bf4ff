"""cvsid from Python: the cardiovascular and baroreflex engine (simulate, simulate_batch, fit,
study, params), readers of its HDF5 results into pandas DataFrames, and its plots.

    import cvsid
    sim = cvsid.simulate("closed-loop", protocol="bruce", params={"K2": 1.2})
    sim.beat_readings.plot(x="reading_time_s", y=["sbp_ao", "dbp_ao"])
    fits = cvsid.fit("data/sets/synthetic/patients.csv", free=["K2", "T1", "T2"], until=60, threads=2)
    fits.table[["patient_id", "K2", "K2_lo", "K2_hi", "status"]]

API reference: python/README.md. The engine functions live in the compiled module
cvsid._cvsid; the readers (cvsid.readers) and plots (cvsid.plots, `python3 -m cvsid.plot_command`)
need only h5py, pandas and matplotlib, so they import without it.
"""
from .readers import (Recording, SchemaError, read_batch, read_batch_readings, read_fit, read_fit_correlation,  # noqa: F401
                      read_fit_profiles, read_fit_starts, read_fit_traces, read_root, read_simulation,
                      read_population, read_population_diagnostics, read_simulation_readings, read_signals,
                      read_study, read_study_indices, read_tune, read_tune_optimum)

# The names of cvsid.api, which imports the compiled module: loaded on first use (PEP 562), so
# `import cvsid` and the readers work where the module was not built (cvsid plot).
_ENGINE = ("simulate", "simulate_batch", "fit", "fit_population", "study", "params", "parameter_set", "read_wfdb", "load_cohort",
           "InputError", "LibraryError", "Simulation", "Batch", "Fit", "Population", "Study", "MODELS", "__version__")


def __getattr__(name):
    if name in _ENGINE:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'cvsid' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_ENGINE))
