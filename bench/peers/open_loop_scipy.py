#!/usr/bin/python3
"""Independent peer of docs/model.md model A (open-loop circulation), integrated with SciPy.

Run with Debian's interpreter (numpy, scipy):
    /usr/bin/python3 bench/peers/open_loop_scipy.py --beats 40 --valves timed --rtol 1e-8 --atol 1e-6 --json

What it computes (exactly docs/model.md, model A):
  14 states in SI: V_ao V_sa V_sv V_ra V_pa V_par V_pv V_la (m^3), Q_ao Q_sa Q_sv Q_pa Q_par Q_pv (m^3/s).
  Ventricles are semi-sinusoidal pressure sources; valves are modulated resistances
  (R_open = 1e5, R_closed = 1e13 Ns/m^5), either `timed` (Table 3.2 intervals of tau,
  half-open, wrapping past T) or `pressure` (open iff dP > 0).

How it integrates:
  solve_ivp (Radau by default, or LSODA) with an analytic Jacobian, beat segment by beat
  segment. Every segment ends exactly at a discontinuity of the right-hand side: each timed
  valve switching instant (timed mode), tau = Tsys (end of the sinusoidal source) and tau = 0
  (beat start); the solver is restarted there. In pressure mode the RHS is continuous across
  dP = 0 (both branches give Q = 0 there), so only tau = 0 and tau = Tsys are breakpoints.
  Inside a timed-mode segment the valve states are constant and are evaluated at the segment's
  midpoint, so a boundary instant is never classified by floating-point luck.
  atol is given in ml and ml/s; the per-state absolute tolerance is atol * 1e-6 in SI.

Output: wall_s (integration only), beats, beats_per_s, and max/min/mean of the pressures
(mmHg) over beat N = [(N-1)T, NT], taken on a 1 ms grid evaluated from the solver's dense
output (t_eval) in the last beat.
"""
import argparse
import json
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

MMHG = 133.322368  # Pa per mmHg
ML = 1e-6  # m^3 per ml

# ---- parameters (SI), docs/model.md model A table ----
K = {  # elastances N/m^5 = Pa/m^3
    "ao": 4.44e8, "sa": 6.0e7, "sv": 1.33e6, "ra": 2e7,
    "pa": 14.92e8, "par": 5e7, "pv": 3.33e6, "la": 2e7,
}
R = {  # segment resistances Ns/m^5 (outflow of each compartment)
    "ao": 60e5, "sa": 1267e5, "sv": 100e5, "pa": 45e5, "par": 110e5, "pv": 25e5,
}
L = {  # inertances Ns^2/m^5
    "ao": 1e5, "sa": 2.4e5, "sv": 1.7e5, "pa": 1e5, "par": 2.4e5, "pv": 1.7e5,
}
R_OPEN = 1e5
R_CLOSED = 1e13

T = 0.75  # s, 80 bpm
TSYS = 0.34  # s
LV_PS, LV_PD = 120.0 * MMHG, 5.0 * MMHG
RV_PS, RV_PD = 21.0 * MMHG, 2.0 * MMHG

# timed valve intervals of tau, half-open [a, b), wrapping past T when b > T
VALVE_INTERVALS = {
    "av": (0.077, 0.250),
    "pvalve": (0.035, 0.296),
    "tv": (0.361, T + 0.001),
    "mv": (0.374, T + 0.001),
}

COMPARTMENTS = ["ao", "sa", "sv", "ra", "pa", "par", "pv", "la"]
SEGMENTS = ["ao", "sa", "sv", "pa", "par", "pv"]
STATE_NAMES = ["V_" + c for c in COMPARTMENTS] + ["Q_" + s for s in SEGMENTS]
N = 14
iV = {c: i for i, c in enumerate(COMPARTMENTS)}
iQ = {s: 8 + i for i, s in enumerate(SEGMENTS)}
# segment s flows from compartment s to the next one
DOWNSTREAM = {"ao": "sa", "sa": "sv", "sv": "ra", "pa": "par", "par": "pv", "pv": "la"}

INITIAL_MMHG = {"ao": 90, "sa": 88, "sv": 5, "ra": 4, "pa": 12, "par": 11, "pv": 6, "la": 5}


def initial_state():
    x = np.zeros(N)
    for c, p in INITIAL_MMHG.items():
        x[iV[c]] = p * MMHG / K[c]
    return x


def timed_open(valve, tau):
    a, b = VALVE_INTERVALS[valve]
    if b <= T:
        return a <= tau < b
    return tau >= a or tau < b - T


def source_pressures(tau):
    """LV and RV source pressures (Pa) at phase tau (s) in [0, T]."""
    if tau < TSYS:
        s = math.sin(math.pi * tau / TSYS)
        return LV_PD + (LV_PS - LV_PD) * s, RV_PD + (RV_PS - RV_PD) * s
    return LV_PD, RV_PD


def build_linear_part():
    """Matrix A0 of everything except the valves (dx = A0 x + valve terms)."""
    A = np.zeros((N, N))
    for s in SEGMENTS:
        up, dn = s, DOWNSTREAM[s]
        q = iQ[s]
        # volume balance: Q_s leaves `up`, enters `dn`
        A[iV[up], q] -= 1.0
        A[iV[dn], q] += 1.0
        # momentum: I dQ = K_up V_up - K_dn V_dn - R Q
        A[q, iV[up]] += K[up] / L[s]
        A[q, iV[dn]] -= K[dn] / L[s]
        A[q, q] -= R[s] / L[s]
    return A


A0 = build_linear_part()


class Segment:
    """RHS and Jacobian on one interval [t0, t1] of one beat starting at tb."""

    def __init__(self, mode, tb, t0, t1):
        self.mode = mode
        self.tb = tb
        if mode == "timed":
            taum = 0.5 * (t0 + t1) - tb
            self.g = {v: 1.0 / (R_OPEN if timed_open(v, taum) else R_CLOSED) for v in VALVE_INTERVALS}
            self.J = self._jac(self.g)

    @staticmethod
    def _jac(g):
        J = A0.copy()
        # Q_av = g_av (P_lv - K_ao V_ao): into ao
        J[iV["ao"], iV["ao"]] -= g["av"] * K["ao"]
        # Q_mv = g_mv (K_la V_la - P_lv): out of la
        J[iV["la"], iV["la"]] -= g["mv"] * K["la"]
        # Q_tv = g_tv (K_ra V_ra - P_rv): out of ra
        J[iV["ra"], iV["ra"]] -= g["tv"] * K["ra"]
        # Q_pvalve = g_pv (P_rv - K_pa V_pa): into pa
        J[iV["pa"], iV["pa"]] -= g["pvalve"] * K["pa"]
        return J

    def _conductances(self, x, plv, prv):
        if self.mode == "timed":
            return self.g
        P = {c: K[c] * x[iV[c]] for c in ("ao", "la", "ra", "pa")}
        dp = {"av": plv - P["ao"], "mv": P["la"] - plv, "tv": P["ra"] - prv, "pvalve": prv - P["pa"]}
        return {v: 1.0 / (R_OPEN if dp[v] > 0.0 else R_CLOSED) for v in dp}

    def rhs(self, t, x):
        plv, prv = source_pressures(t - self.tb)
        g = self._conductances(x, plv, prv)
        p_ao = K["ao"] * x[iV["ao"]]
        p_la = K["la"] * x[iV["la"]]
        p_ra = K["ra"] * x[iV["ra"]]
        p_pa = K["pa"] * x[iV["pa"]]
        q_av = g["av"] * (plv - p_ao)
        q_mv = g["mv"] * (p_la - plv)
        q_tv = g["tv"] * (p_ra - prv)
        q_pv = g["pvalve"] * (prv - p_pa)
        dx = A0 @ x
        dx[iV["ao"]] += q_av
        dx[iV["la"]] -= q_mv
        dx[iV["ra"]] -= q_tv
        dx[iV["pa"]] += q_pv
        return dx

    def jac(self, t, x):
        if self.mode == "timed":
            return self.J
        plv, prv = source_pressures(t - self.tb)
        return self._jac(self._conductances(x, plv, prv))


def breakpoints(mode):
    """Sorted tau values in (0, T) where the RHS is discontinuous (plus 0 and T)."""
    pts = {0.0, TSYS, T}
    if mode == "timed":
        for a, b in VALVE_INTERVALS.values():
            for p in (a, b):
                p = p - T if p > T else p
                if 0.0 < p < T:
                    pts.add(p)
    return sorted(pts)


def pressures_mmhg(y, tb, t):
    """Pressures (mmHg) at all sites for states y (14, n) at times t (n)."""
    out = {c: K[c] * y[iV[c]] / MMHG for c in COMPARTMENTS}
    src = np.array([source_pressures(ti - tb) for ti in t])
    out["lv"] = src[:, 0] / MMHG
    out["rv"] = src[:, 1] / MMHG
    return out


def run(beats, mode, method, rtol, atol_ml, use_jac=True, grid_s=1e-3):
    x = initial_state()
    atol = np.full(N, atol_ml * ML)  # volumes in m^3 (ml*1e-6), flows in m^3/s (ml/s*1e-6)
    taus = breakpoints(mode)
    nb = len(taus) - 1
    last_tb = (beats - 1) * T
    grid = last_tb + grid_s * np.arange(int(math.floor(T / grid_s + 1e-9)) + 1)
    ts, ys = [], []
    stats = {"nfev": 0, "njev": 0, "nlu": 0, "segments": 0}
    wall = 0.0
    for b in range(beats):
        tb = b * T
        for k in range(nb):
            t0 = tb + taus[k]
            t1 = (b + 1) * T if k == nb - 1 else tb + taus[k + 1]
            seg = Segment(mode, tb, t0, t1)
            t_eval = None
            if b == beats - 1:
                lo = t0 - 1e-12 if k == 0 else t0
                sel = grid[(grid >= lo) & (grid <= t1 + 1e-12)]
                t_eval = np.clip(sel, t0, t1)
            kw = {"jac": seg.jac} if use_jac else {}
            c0 = time.perf_counter()
            sol = solve_ivp(seg.rhs, (t0, t1), x, method=method, rtol=rtol, atol=atol,
                            t_eval=t_eval, **kw)
            wall += time.perf_counter() - c0
            if sol.status != 0:
                raise RuntimeError(f"solve_ivp failed in beat {b + 1} on [{t0}, {t1}]: {sol.message}")
            x = sol.y[:, -1].copy()
            if t_eval is not None and sol.t.size:
                ts.append(sol.t)
                ys.append(sol.y)
            stats["nfev"] += int(sol.nfev)
            stats["njev"] += int(sol.njev)
            stats["nlu"] += int(sol.nlu)
            stats["segments"] += 1
    t = np.concatenate(ts)
    y = np.concatenate(ys, axis=1)
    P = pressures_mmhg(y, last_tb, t)
    summary = {site: {"max": float(np.max(v)), "min": float(np.min(v)), "mean": float(np.mean(v))}
               for site, v in P.items()}
    return wall, summary, stats, x


def main(argv=None):
    ap = argparse.ArgumentParser(description="SciPy peer of docs/model.md model A (open-loop circulation).")
    ap.add_argument("--beats", type=int, default=40, help="number of beats to integrate (default 40)")
    ap.add_argument("--valves", choices=["timed", "pressure"], default="timed")
    ap.add_argument("--method", choices=["Radau", "LSODA", "BDF"], default="Radau")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--atol", type=float, default=1e-3, help="absolute tolerance in ml and ml/s (default 1e-3)")
    ap.add_argument("--grid-ms", type=float, default=1.0,
                    help="spacing (ms) of the grid on which beat N's max/min are taken (default 1)")
    ap.add_argument("--no-jac", action="store_true", help="let the solver difference its Jacobian")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    a = ap.parse_args(argv)
    if a.beats < 1:
        ap.error("--beats must be >= 1")
    if not (a.rtol > 0 and a.atol > 0):
        ap.error("--rtol and --atol must be > 0")
    if not 0 < a.grid_ms <= 750:
        ap.error("--grid-ms must be in (0, 750]")

    wall, summary, stats, xend = run(a.beats, a.valves, a.method, a.rtol, a.atol, not a.no_jac,
                                   a.grid_ms * 1e-3)
    res = {
        "peer": "scipy.integrate.solve_ivp",
        "model": "open-loop",
        "valves": a.valves,
        "method": a.method,
        "analytic_jacobian": not a.no_jac,
        "rtol": a.rtol,
        "atol_ml": a.atol,
        "beats": a.beats,
        "wall_s": wall,
        "beats_per_s": a.beats / wall if wall > 0 else float("inf"),
        "beat": a.beats,
        "beat_interval_s": [(a.beats - 1) * T, a.beats * T],
        "grid_s": a.grid_ms * 1e-3,
        **stats,
    }
    for site in ("ao", "sa", "pa", "par"):
        res[f"p_{site}_max_mmHg"] = summary[site]["max"]
        res[f"p_{site}_min_mmHg"] = summary[site]["min"]
    res["pressures_mmHg"] = summary
    res["final_state"] = dict(zip(STATE_NAMES, xend.tolist()))
    if a.json:
        json.dump(res, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(f"model A, valves={a.valves}, {a.method}, rtol={a.rtol:g}, atol={a.atol:g} ml: "
              f"{a.beats} beats in {wall:.3f} s ({res['beats_per_s']:.1f} beats/s)")
        print(f"beat {a.beats} [{(a.beats - 1) * T:.2f}, {a.beats * T:.2f}] s, mmHg max/min/mean:")
        for site in ["lv", "ao", "sa", "sv", "ra", "rv", "pa", "par", "pv", "la"]:
            s = summary[site]
            print(f"  p_{site:<4} {s['max']:8.2f} {s['min']:8.2f} {s['mean']:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
