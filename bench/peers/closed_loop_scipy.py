#!/usr/bin/python3
"""Independent peer of docs/model.md model D (closed loop: circulation + baroreflex), integrated and
fitted with SciPy: the benchmark "fit one patient with model D" (bench/fit_peer.sh).

Run with Debian's interpreter (numpy, scipy):
    /usr/bin/python3 bench/peers/closed_loop_scipy.py --until 120 --json
    /usr/bin/python3 bench/peers/closed_loop_scipy.py --simulate-only --until 60 --reading-every 5 \\
        --K2 0.4325030956432231 --T1 3.082259447210881 --T2 10.93381201328887 --json

What it computes (exactly docs/model.md "Model D" with the legacy-exercise parameter set, as
core/models/closed_loop.hpp implements it: exercise inotropy and muscle pump off):
  20 states in SI: V_ao V_sa V_sv V_ra V_pa V_par V_pv V_la (m^3), Q_ao Q_sa Q_sv Q_pa Q_par Q_pv
  (m^3/s), V_lv V_rv (m^3), Pbar (Pa), x1, S (-), phi (beats). Model A's circulation with
  elastance ventricles E(tau) = Emin + (Emax - Emin) sin(pi tau / Tsys) for tau < Tsys
  (tau = frac(phi) 60/HR, Tsys = 0.34 s sqrt(T / 0.75 s)), diode valves (R_open = 1e5,
  R_closed = 1e13 Ns/m^5), the sensed pressure tau_map dPbar/dt = P_sa - Pbar, the baroreflex of
  model B on Pbar (S-curve, T1 receptor, T2 sympathetic, sigma = K2 S) and its two effectors:
  Emax = L1 D0 - sigma and R_Sar(t) = R_Sar / (1 + k_w w) exp(-G_R (sigma - sigma_0)); exercise
  sets K_Svn(t) = K_Svn (1 + k_v w) and G_h(t) = G_h (1 - g_w w). Inputs HR(t) (bpm) and w(t)
  are piecewise linear through the inputs CSV (held constant outside it); the run starts at the
  CSV's first time with docs/model.md's initial state.
  Readings (core/readings.hpp BeatReadings, docs/model.md "Observables"): SBP/DBP at time t_k are the
  max/min of p_ao over [t_k - 60/HR(t_k), t_k] (clipped at the start of the run) on a uniform
  grid of spacing <= 1 ms with both ends, plus the solver's step points inside the window. The
  run ends at the last reading time.

How it integrates:
  solve_ivp (Radau by default, or BDF / LSODA via --method) with an analytic Jacobian (--no-jac:
  the solver's finite differences), dense_output for the reading grids. rtol = --rtol, and the
  absolute tolerance per state is --atol times the C++ state scale (ClosedLoop::state_scale):
  1e-6 for volumes and flows (atol in ml, ml/s), 133.322368 for Pbar (mmHg), 1 for x1, S, phi.
  The RHS is continuous with kinks (ClosedLoop::roots): the phase wrap phi = integer, the end of
  systole tau = Tsys, and the four valves' dP = 0. The phase kinks do not depend on the state or
  the parameters (phi(t) is the integral of HR/60, piecewise quadratic), so they are computed
  once from the inputs and the solver is restarted at each of them; inside a segment the branch
  (systole of beat k or diastole) is fixed, evaluated at the segment, never at its ends. The
  valve kinks are crossed under the solver's error control (no restart there; the C++ locates
  them as roots and restarts).

The fit: scipy.optimize.least_squares (--fit-method trf with the C++ bounds [default/10,
default*10], or lm unbounded) over theta = ln(K2, T1, T2) from docs/model.md's defaults (0.48, 4, 10)
as `cvsid fit` does, residuals (model - data) / 3 mmHg for SBP and DBP at every reading with
time <= --until, Jacobian by least_squares' '2-point' finite differences. Its relative step is
--diff-step (default 1e-2 in ln p): SciPy's default sqrt(eps) ~ 1.5e-8 is far below the noise an
adaptive integrator at rtol 1e-6 leaves in the readings (~1e-3 mmHg) and gives a meaningless
Jacobian; at the start, 60 s of data, Radau, the T1 column moves by 35% between steps 1e-2 and
1e-3 and by a factor 5 at 1e-4 (K2: 2% and 25%). Stopping: SciPy's default ftol = xtol = 1e-8.

Output: estimate (K2, T1, T2), cost (0.5 sum r^2, as Ceres reports it), nfev and njev of
least_squares (trf's nfev leaves out the finite-difference calls), n_simulations (every model run,
= nfev + 3 njev), wall_s (the fit, in process, without start-up), until_s, n_readings, status and
message. --simulate-only prints the readings (and integration statistics) instead.
Validation (P00100, 60 s, readings every 5 s, truth K2/T1/T2): Radau, BDF and LSODA at
rtol = atol = 1e-6 agree with `cvsid simulate` within 0.002 mmHg at every reading; Radau takes
~17 s of one core for the 60 s, BDF ~12 s, LSODA ~3.6 s (--method LSODA is the fast choice).
"""
import argparse
import bisect
import csv
import json
import math
import os
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, least_squares

MMHG = 133.322368  # Pa per mmHg
ML = 1e-6  # m^3 per ml
E2PA = MMHG / ML  # (mmHg/ml) * m^3 -> Pa

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "data", "sets", "synthetic")

# ---- parameters (SI for the circulation), core/models/open_loop.cpp + closed_loop.cpp ----
PARAMS = {
    "K_Sao": 4.44e8, "R_Sao": 60e5, "I_Sao": 1e5,
    "K_Sar": 6.0e7, "R_Sar": 1267e5, "I_Sar": 2.4e5,
    "K_Svn": 1.33e6, "R_Svn": 100e5, "I_Svn": 1.7e5,
    "K_Sra": 2e7,
    "K_PAR": 14.92e8, "R_PAR": 45e5, "I_PAR": 1e5,
    "K_Par": 5e7, "R_Par": 110e5, "I_Par": 2.4e5,
    "K_Pvn": 3.33e6, "R_Pvn": 25e5, "I_Pvn": 1.7e5,
    "K_Pla": 2e7,
    "R_open": 1e5, "R_closed": 1e13,
    "Emin_lv": 0.06, "Emin_rv": 0.04, "Emax_rv": 0.55,  # mmHg/ml
    "tau_map": 1.5,  # s
    "P_mid": 104.0, "k_s": 18.0,  # mmHg
    "K1": 2.0, "T1": 4.0, "G_h": 1.0, "G_n": 1.0, "K2": 0.48, "T2": 10.0,
    "D0": 1.24, "L1": 1.69, "ESV": 50.0,
    "k_w": 0.3, "g_w": 0.5, "k_v": 1.0, "G_R": 4.0, "sigma_0": 0.12,
}
FREE = ["K2", "T1", "T2"]
SIGMA_MMHG = 3.0

STATE_NAMES = ["V_ao", "V_sa", "V_sv", "V_ra", "V_pa", "V_par", "V_pv", "V_la",
               "Q_ao", "Q_sa", "Q_sv", "Q_pa", "Q_par", "Q_pv", "V_lv", "V_rv", "Pbar", "x1", "S", "phi"]
N = 20
(V_AO, V_SA, V_SV, V_RA, V_PA, V_PAR, V_PV, V_LA, Q_AO, Q_SA, Q_SV, Q_PA, Q_PAR, Q_PV,
 V_LV, V_RV, PBAR, X1, S_, PHI) = range(N)
STATE_SCALE = np.array([ML] * 16 + [MMHG, 1.0, 1.0, 1.0])  # ClosedLoop::state_scale


def s_curve(map_mmhg, p):
    return 1.0 / (1.0 + math.exp(-(map_mmhg - p["P_mid"]) / p["k_s"]))


def initial_state(p):
    """docs/model.md: pressures ao 95, sa 92, sv 11, ra 3, pa 12, par 10, pv 6, la 5 mmHg (resting
    elastances), flows 0, V_lv = V_rv = 120 ml, Pbar = 92 mmHg, x1 = S = B'(92), phi = 0."""
    x = np.zeros(N)
    for i, (k, mmhg) in enumerate(zip(["K_Sao", "K_Sar", "K_Svn", "K_Sra", "K_PAR", "K_Par", "K_Pvn", "K_Pla"],
                                      [95, 92, 11, 3, 12, 10, 6, 5])):
        x[i] = mmhg * MMHG / p[k]
    x[V_LV] = x[V_RV] = 120 * ML
    x[PBAR] = 92 * MMHG
    x[X1] = x[S_] = s_curve(92.0, p)
    return x


class Inputs:
    """HR (bpm) and workload, piecewise linear through the CSV samples, held outside; the
    phase phi(t) = int_{t0}^t HR/60 exactly (piecewise quadratic)."""

    def __init__(self, path):
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        self.t = np.array([float(r["time_s"]) for r in rows])
        self.hr = np.array([float(r["hr_bpm"]) for r in rows])
        self.w = np.array([float(r["workload"]) for r in rows])
        if not np.all(np.diff(self.t) > 0):
            raise ValueError(f"{path}: time_s must be strictly increasing")
        self.t0 = float(self.t[0])
        self._t, self._hr, self._w = self.t.tolist(), self.hr.tolist(), self.w.tolist()
        self.slope = np.diff(self.hr) / np.diff(self.t)
        # phase (beats) at the sample times
        self.Phi = np.concatenate([[0.0], np.cumsum(0.5 * (self.hr[1:] + self.hr[:-1]) * np.diff(self.t) / 60.0)])

    def at(self, t):
        """(HR, w) at time t (scalar; as np.interp, in plain floats: it is called by every RHS)."""
        ts = self._t
        if t <= ts[0]:
            return self._hr[0], self._w[0]
        if t >= ts[-1]:
            return self._hr[-1], self._w[-1]
        i = bisect.bisect_right(ts, t) - 1
        f = (t - ts[i]) / (ts[i + 1] - ts[i])
        hr, w = self._hr, self._w
        return hr[i] + f * (hr[i + 1] - hr[i]), w[i] + f * (w[i + 1] - w[i])

    def phase(self, t):
        if t <= self.t0:
            return self.hr[0] * (t - self.t0) / 60.0
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        d = t - self.t[i]
        if i >= len(self.t) - 1:
            return self.Phi[-1] + self.hr[-1] * d / 60.0
        return self.Phi[i] + (self.hr[i] * d + 0.5 * self.slope[i] * d * d) / 60.0

    def time_of_phase(self, k):
        """t >= t0 with phi(t) = k."""
        i = int(np.searchsorted(self.Phi, k, side="right")) - 1
        r = 60.0 * (k - self.Phi[i])
        h = self.hr[i]
        if i >= len(self.t) - 1:
            return self.t[-1] + r / h
        s = self.slope[i]
        return self.t[i] + 2.0 * r / (h + math.sqrt(h * h + 2.0 * s * r))  # root of s d^2/2 + h d = r

    def schedule(self, t_end):
        """Smooth pieces of the RHS on [t0, t_end]: (t_a, t_b, beat k, systole?). Beat k runs from
        phi = k to phi = k + 1; its systole ends where frac(phi) 60/HR(t) = 0.34 sqrt(60/HR(t)/0.75)."""
        segs = []
        k = 0
        tb = self.t0
        while tb < t_end:
            tn = self.time_of_phase(k + 1)

            def g(t, k=k):
                hr = self.at(t)[0]
                Tb = 60.0 / hr
                return (self.phase(t) - k) * Tb - 0.34 * math.sqrt(Tb / 0.75)

            ts = brentq(g, tb, tn, xtol=1e-14, rtol=4 * np.finfo(float).eps)
            for a, b, sys_ in ((tb, ts, True), (ts, tn, False)):
                if a < t_end:
                    segs.append((a, min(b, t_end), k, sys_))
            tb, k = tn, k + 1
        return segs


class Piece:
    """RHS and analytic Jacobian of model D on one smooth piece (beat k, systole or diastole)."""

    def __init__(self, p, inputs, k, systole):
        self.p, self.inp, self.k, self.systole = p, inputs, k, systole
        self.g_open, self.g_closed = 1.0 / p["R_open"], 1.0 / p["R_closed"]

    def _common(self, t, x):
        p = self.p
        hr, w = self.inp.at(t)
        Tb = 60.0 / hr
        Ts = 0.34 * math.sqrt(Tb / 0.75)
        if self.systole:
            tau = (x[PHI] - self.k) * Tb
            arg = math.pi * tau / Ts
            act, dact = math.sin(arg), math.cos(arg) * math.pi * Tb / Ts  # d act / d phi
        else:
            act, dact = 0.0, 0.0
        sigma = p["K2"] * x[S_]
        emax = p["L1"] * p["D0"] - sigma
        E_lv = p["Emin_lv"] + (emax - p["Emin_lv"]) * act
        E_rv = p["Emin_rv"] + (p["Emax_rv"] - p["Emin_rv"]) * act
        return hr, w, act, dact, sigma, emax, E_lv, E_rv

    def rhs(self, t, x):
        p = self.p
        x = x.tolist()  # plain floats: scalar arithmetic on numpy scalars is several times slower
        hr, w, act, _, sigma, _, E_lv, E_rv = self._common(t, x)
        P_ao = p["K_Sao"] * x[V_AO]
        P_sa = p["K_Sar"] * x[V_SA]
        P_sv = p["K_Svn"] * (1.0 + p["k_v"] * w) * x[V_SV]
        P_ra = p["K_Sra"] * x[V_RA]
        P_pa = p["K_PAR"] * x[V_PA]
        P_par = p["K_Par"] * x[V_PAR]
        P_pv = p["K_Pvn"] * x[V_PV]
        P_la = p["K_Pla"] * x[V_LA]
        P_lv = E_lv * x[V_LV] * E2PA
        P_rv = E_rv * x[V_RV] * E2PA
        go, gc = self.g_open, self.g_closed
        d = P_lv - P_ao
        Q_av = d * (go if d > 0.0 else gc)
        d = P_la - P_lv
        Q_mv = d * (go if d > 0.0 else gc)
        d = P_ra - P_rv
        Q_tv = d * (go if d > 0.0 else gc)
        d = P_rv - P_pa
        Q_pvv = d * (go if d > 0.0 else gc)
        R_sar = p["R_Sar"] / (1.0 + p["k_w"] * w) * math.exp(-p["G_R"] * (sigma - p["sigma_0"]))
        bp = s_curve(x[PBAR] / MMHG, p)
        bb = p["K1"] * bp - x[X1]
        G_h_t = p["G_h"] * (1.0 - p["g_w"] * w)
        return np.array([
            Q_av - x[Q_AO], x[Q_AO] - x[Q_SA], x[Q_SA] - x[Q_SV], x[Q_SV] - Q_tv,
            Q_pvv - x[Q_PA], x[Q_PA] - x[Q_PAR], x[Q_PAR] - x[Q_PV], x[Q_PV] - Q_mv,
            (P_ao - P_sa - p["R_Sao"] * x[Q_AO]) / p["I_Sao"],
            (P_sa - P_sv - R_sar * x[Q_SA]) / p["I_Sar"],
            (P_sv - P_ra - p["R_Svn"] * x[Q_SV]) / p["I_Svn"],
            (P_pa - P_par - p["R_PAR"] * x[Q_PA]) / p["I_PAR"],
            (P_par - P_pv - p["R_Par"] * x[Q_PAR]) / p["I_Par"],
            (P_pv - P_la - p["R_Pvn"] * x[Q_PV]) / p["I_Pvn"],
            Q_mv - Q_av, Q_tv - Q_pvv,
            (P_sa - x[PBAR]) / p["tau_map"],
            (bp - x[X1]) / p["T1"],
            (G_h_t * p["G_n"] * bb - x[S_]) / p["T2"],
            hr / 60.0,
        ])

    def jac(self, t, x):
        p = self.p
        hr, w, act, dact, sigma, emax, E_lv, E_rv = self._common(t, x)
        K_sv = p["K_Svn"] * (1.0 + p["k_v"] * w)
        K = [p["K_Sao"], p["K_Sar"], K_sv, p["K_Sra"], p["K_PAR"], p["K_Par"], p["K_Pvn"], p["K_Pla"]]
        R = [p["R_Sao"], None, p["R_Svn"], p["R_PAR"], p["R_Par"], p["R_Pvn"]]
        I = [p["I_Sao"], p["I_Sar"], p["I_Svn"], p["I_PAR"], p["I_Par"], p["I_Pvn"]]
        R[1] = p["R_Sar"] / (1.0 + p["k_w"] * w) * math.exp(-p["G_R"] * (sigma - p["sigma_0"]))
        J = np.zeros((N, N))
        # segments: Q_s (index 8 + s) from compartment up -> dn
        for s, (up, dn) in enumerate([(V_AO, V_SA), (V_SA, V_SV), (V_SV, V_RA), (V_PA, V_PAR), (V_PAR, V_PV),
                                      (V_PV, V_LA)]):
            q = Q_AO + s
            J[up, q] -= 1.0
            J[dn, q] += 1.0
            J[q, up] = K[up] / I[s]
            J[q, dn] = -K[dn] / I[s]
            J[q, q] = -R[s] / I[s]
        # vasomotor effector: dR_sar/dS = -G_R K2 R_sar
        J[Q_SA, S_] = p["G_R"] * p["K2"] * R[1] * x[Q_SA] / I[1]
        # valves: dQ/dx of each diode flow, entering/leaving its chambers
        V_lv, V_rv = x[V_LV], x[V_RV]
        P_lv, P_rv = E_lv * V_lv * E2PA, E_rv * V_rv * E2PA
        dPlv = {V_LV: E_lv * E2PA, S_: -p["K2"] * act * V_lv * E2PA, PHI: (emax - p["Emin_lv"]) * dact * V_lv * E2PA}
        dPrv = {V_RV: E_rv * E2PA, PHI: (p["Emax_rv"] - p["Emin_rv"]) * dact * V_rv * E2PA}
        go, gc = self.g_open, self.g_closed

        def valve(dP, pos, neg, src, dst):
            """Q = g dP, dP = sum(pos) - sum(neg) (dicts of partial derivatives); Q leaves src, enters dst."""
            g = go if dP > 0.0 else gc
            for part, sgn in ((pos, 1.0), (neg, -1.0)):
                for j, v in part.items():
                    J[src, j] -= sgn * g * v
                    J[dst, j] += sgn * g * v

        valve(P_lv - K[0] * x[V_AO], dPlv, {V_AO: K[0]}, V_LV, V_AO)  # av: lv -> ao
        valve(K[7] * x[V_LA] - P_lv, {V_LA: K[7]}, dPlv, V_LA, V_LV)  # mv: la -> lv
        valve(K[3] * x[V_RA] - P_rv, {V_RA: K[3]}, dPrv, V_RA, V_RV)  # tv: ra -> rv
        valve(P_rv - K[4] * x[V_PA], dPrv, {V_PA: K[4]}, V_RV, V_PA)  # pulmonary valve: rv -> pa
        # sensing and baroreflex
        bp = s_curve(x[PBAR] / MMHG, p)
        dbp = bp * (1.0 - bp) / (p["k_s"] * MMHG)
        J[PBAR, V_SA] = K[1] / p["tau_map"]
        J[PBAR, PBAR] = -1.0 / p["tau_map"]
        J[X1, PBAR] = dbp / p["T1"]
        J[X1, X1] = -1.0 / p["T1"]
        gain = p["G_h"] * (1.0 - p["g_w"] * w) * p["G_n"]
        J[S_, PBAR] = gain * p["K1"] * dbp / p["T2"]
        J[S_, X1] = -gain / p["T2"]
        J[S_, S_] = -1.0 / p["T2"]
        return J


def reading_windows(inputs, times):
    """Per reading: its uniform grid (core/readings.hpp BeatReadings: n = ceil((t_k - s)/1 ms),
    points s + j (t_k - s)/n, j = 0..n, the last exactly t_k), s = max(t0, t_k - 60/HR(t_k))."""
    out = []
    for tk in times:
        hr, _ = inputs.at(tk)
        s = max(inputs.t0, tk - 60.0 / hr)
        n = max(1, int(math.ceil((tk - s) / 1e-3 - 1e-9)))
        g = s + np.arange(n + 1) * ((tk - s) / n)
        g[-1] = tk
        out.append((s, tk, g))
    return out


def simulate(p, inputs, times, method="Radau", rtol=1e-6, atol=1e-6, use_jac=True, schedule=None, windows=None):
    """SBP/DBP (mmHg) of p_ao at the reading times; stats of the integration."""
    t_end = float(times[-1])
    schedule = schedule if schedule is not None else inputs.schedule(t_end)
    windows = windows if windows is not None else reading_windows(inputs, times)
    R = len(times)
    sbp = np.full(R, -np.inf)
    dbp = np.full(R, np.inf)
    x = initial_state(p)
    atol_v = atol * STATE_SCALE
    K_ao = p["K_Sao"]
    stats = {"nfev": 0, "njev": 0, "nlu": 0, "steps": 0, "segments": 0}
    first = 0
    for (ta, tb, k, sys_) in schedule:
        piece = Piece(p, inputs, k, sys_)
        kw = {"jac": piece.jac} if use_jac else {}
        sol = solve_ivp(piece.rhs, (ta, tb), x, method=method, rtol=rtol, atol=atol_v, dense_output=True, **kw)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp failed on [{ta}, {tb}]: {sol.message}")
        x = sol.y[:, -1].copy()
        stats["nfev"] += int(sol.nfev)
        stats["njev"] += int(sol.njev)
        stats["nlu"] += int(sol.nlu)
        stats["steps"] += sol.t.size - 1
        stats["segments"] += 1
        # readings whose window meets [ta, tb]
        while first < R and windows[first][1] < ta:
            first += 1
        r = first
        while r < R and windows[r][0] <= tb:
            s, tk, g = windows[r]
            if tk >= ta:
                sel = g[(g >= ta) & (g <= tb)]
                vals = []
                if sel.size:
                    vals.append(sol.sol(sel)[V_AO])
                inside = (sol.t[1:] > s) & (sol.t[1:] < tk)  # step ends inside the window (max/min only)
                if inside.any():
                    vals.append(sol.y[V_AO, 1:][inside])
                if vals:
                    v = np.concatenate(vals) * (K_ao / MMHG)
                    sbp[r] = max(sbp[r], float(v.max()))
                    dbp[r] = min(dbp[r], float(v.min()))
            r += 1
    return sbp, dbp, stats, x


def read_beat(path, until):
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f)]
    t = np.array([float(r["time_s"]) for r in rows])
    sbp = np.array([float(r["sbp_mmHg"]) for r in rows])
    dbp = np.array([float(r["dbp_mmHg"]) for r in rows])
    keep = t <= until
    return t[keep], sbp[keep], dbp[keep]


def fit(inputs, t, sbp_d, dbp_d, method, rtol, atol, use_jac, fit_method, diff_step, ftol, xtol, max_nfev):
    schedule = inputs.schedule(float(t[-1]))
    windows = reading_windows(inputs, t)
    theta0 = np.log([PARAMS[n] for n in FREE])
    lo, hi = theta0 - math.log(10.0), theta0 + math.log(10.0)  # `cvsid fit` default bounds
    count = {"sims": 0}

    def residuals(theta):
        p = dict(PARAMS)
        p.update(zip(FREE, np.exp(theta)))
        count["sims"] += 1
        sbp, dbp, _, _ = simulate(p, inputs, t, method, rtol, atol, use_jac, schedule, windows)
        return np.concatenate([(sbp - sbp_d) / SIGMA_MMHG, (dbp - dbp_d) / SIGMA_MMHG])

    kw = dict(jac="2-point", method=fit_method, diff_step=diff_step, ftol=ftol, xtol=xtol, max_nfev=max_nfev)
    if fit_method != "lm":
        kw["bounds"] = (lo, hi)
    c0 = time.perf_counter()
    res = least_squares(residuals, theta0, **kw)
    wall = time.perf_counter() - c0
    return res, wall, count["sims"]


def emit(result, as_json, lines):
    """Writes the result as JSON (--json) or as the given human-readable lines."""
    if as_json:
        json.dump(result, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(description="SciPy peer of docs/model.md model D: simulate or fit K2, T1, T2 of P00100.")
    ap.add_argument("--inputs", default=os.path.join(DATA, "P00100_inputs.csv"), help="time_s,hr_bpm,workload CSV")
    ap.add_argument("--beat", default=os.path.join(DATA, "P00100_beat.csv"), help="time_s,sbp_mmHg,dbp_mmHg CSV (ao)")
    ap.add_argument("--until", type=float, default=math.inf, help="use readings with time <= S only (default all)")
    ap.add_argument("--method", choices=["Radau", "BDF", "LSODA"], default="Radau")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--atol", type=float, default=1e-6, help="absolute tolerance in ml, ml/s, mmHg (Pbar), 1 (x1, S, phi)")
    ap.add_argument("--no-jac", action="store_true", help="let the solver difference its Jacobian")
    ap.add_argument("--fit-method", choices=["trf", "lm"], default="trf")
    ap.add_argument("--diff-step", type=float, default=1e-2, help="least_squares relative FD step in ln p (default 1e-2)")
    ap.add_argument("--ftol", type=float, default=1e-8)
    ap.add_argument("--xtol", type=float, default=1e-8)
    ap.add_argument("--max-nfev", type=int, default=None)
    ap.add_argument("--simulate-only", action="store_true", help="one simulation at --K2 --T1 --T2, print the readings")
    ap.add_argument("--reading-every", type=float, default=0.0,
                    help="with --simulate-only: readings at S, 2S, ... <= --until instead of the beat CSV's times")
    for n in FREE:
        ap.add_argument("--" + n, type=float, default=PARAMS[n])
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    a = ap.parse_args(argv)
    if not (a.rtol > 0 and a.atol > 0):
        ap.error("--rtol and --atol must be > 0")
    if not a.until > 0:
        ap.error("--until must be > 0")
    inputs = Inputs(a.inputs)

    if a.simulate_only:
        if a.reading_every > 0:
            if not math.isfinite(a.until):
                ap.error("--reading-every needs --until")
            t = a.reading_every * np.arange(1, int(math.floor(a.until / a.reading_every + 1e-9)) + 1)
        else:
            t, _, _ = read_beat(a.beat, a.until)
        p = dict(PARAMS)
        p.update({n: getattr(a, n) for n in FREE})
        c0 = time.perf_counter()
        sbp, dbp, stats, xend = simulate(p, inputs, t, a.method, a.rtol, a.atol, not a.no_jac)
        wall = time.perf_counter() - c0
        res = {"peer": "scipy.integrate.solve_ivp", "model": "closed-loop", "method": a.method,
               "analytic_jacobian": not a.no_jac, "rtol": a.rtol, "atol": a.atol,
               "params": {n: p[n] for n in FREE}, "wall_s": wall, **stats,
               "time_s": t.tolist(), "sbp_mmHg": sbp.tolist(), "dbp_mmHg": dbp.tolist(),
               "final_state": dict(zip(STATE_NAMES, xend.tolist()))}
        emit(res, a.json, [f"model D, {a.method}, rtol={a.rtol:g}, atol={a.atol:g}: {t[-1]:g} s in {wall:.2f} s, "
                           f"{stats['steps']} steps"]
             + [f"  t={tk:7.1f}  SBP {s:8.3f}  DBP {d:8.3f}" for tk, s, d in zip(t, sbp, dbp)])
        return 0

    t, sbp_d, dbp_d = read_beat(a.beat, a.until)
    if t.size == 0:
        ap.error(f"no reading at or before --until {a.until}")
    res, wall, sims = fit(inputs, t, sbp_d, dbp_d, a.method, a.rtol, a.atol, not a.no_jac, a.fit_method,
                          a.diff_step, a.ftol, a.xtol, a.max_nfev)
    est = dict(zip(FREE, np.exp(res.x).tolist()))
    out = {"peer": "scipy.optimize.least_squares + scipy.integrate.solve_ivp", "model": "closed-loop",
           "fit_method": a.fit_method, "jac": "2-point", "diff_step": a.diff_step, "method": a.method,
           "analytic_jacobian": not a.no_jac, "rtol": a.rtol, "atol": a.atol,
           "estimate": est, "start": {n: PARAMS[n] for n in FREE}, "cost": float(res.cost),
           "nfev": int(res.nfev), "njev": int(res.njev) if res.njev is not None else None,
           "n_simulations": sims, "wall_s": wall, "until_s": a.until if math.isfinite(a.until) else None,
           "t_end_s": float(t[-1]), "n_readings": int(t.size), "n_residuals": int(2 * t.size),
           "status": int(res.status), "success": bool(res.success), "message": res.message}
    emit(out, a.json, [f"estimate {est}  cost {res.cost:.4f}  nfev {res.nfev} njev {res.njev} simulations {sims} "
                       f"wall {wall:.1f} s  ({res.message})"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
