#!/usr/bin/python3
"""Fuzz the cvsid command line and its TOML configs for a while and report what was tried.

Every run must end in exit 0, 2 or 3; a 2 or 3 with exactly one error line, the last on stderr
("cvsid: error: ..." / "cvsid: library error: ..."; progress lines may precede it); never a signal, never a hang (a run longer
than --timeout counts as a hang); a run that exits 0 leaves an --out that h5py opens; no run
leaves "<out>.tmp" or "<out>.lock" behind.

  bench/fuzz_cli.py [--cvsid build/cli/cvsid] [--seconds 180] [--timeout 60] [--seed 1]

Prints one line per failure and a summary (runs per command, exit codes, failures); exit status
1 if any run broke a rule.
"""
import argparse
import collections
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

import h5py

NUMBERS = ["0", "-1", "1", "2", "3", "0.5", "1e-12", "1e-6", "1e300", "-1e300", "inf", "-inf", "nan", "abc", "",
           "2000000000", "99999999999999999999", "0x10", "1,5", "  7", "1e-320"]
PARAMS = ["K_Sao", "R_Sar", "T", "Tsys", "Ps_lv", "Pd_lv", "K2", "G_R", "tau_map", "alpha", "K_XX", "", "=", "K_Sao="]


def num():
    return random.choice(NUMBERS)


def small_positive():
    return random.choice(["1", "2", "3", "0.5", "0.1", "0.01"])


def valid_simulate_args(tmp, files):
    """A run that should succeed: short, with plausible values; the options still vary."""
    model = random.choice(["open-loop", "closed-loop"])
    a = ["simulate", "--model", model]
    if model == "open-loop":
        a += random.choice([["--beats", random.choice(["2", "3", "5"])], ["--duration", "2"], ["--until-steady", "--max-beats", "5"]])
        a += random.choice([[], ["--valves", "pressure"], ["--record-beats", "1"], ["--batch", files[3]]])
    else:
        a += random.choice([["--protocol", "rest"], ["--inputs", files[0]]]) + ["--duration", random.choice(["2", "5"])]
    if random.random() < 0.3:
        a += ["--integrator", random.choice(["cvodes", "batch"])]
    if random.random() < 0.3:
        a += ["--set", random.choice(["K_Sao=4e8", "R_Sar=1.2e8", "K_Sao=1e300"])]
    return a


def simulate_args(tmp, files):
    if random.random() < 0.4:
        return valid_simulate_args(tmp, files)
    a = ["simulate", "--model", random.choice(["open-loop", "closed-loop", "controller", "baroreflex", "x"])]
    opts = {
        "--beats": lambda: random.choice([small_positive(), num()]),
        "--duration": lambda: random.choice([small_positive(), "5", num()]),
        "--sample-every": lambda: random.choice(["0.01", "0.001", num()]),
        "--record-beats": lambda: random.choice(["0", "1", num()]),
        "--rtol": lambda: random.choice(["1e-6", "1e-3", num()]),
        "--atol": lambda: random.choice(["1e-6", num()]),
        "--set": lambda: random.choice(PARAMS) + "=" + num(),
        "--valves": lambda: random.choice(["timed", "pressure", "x"]),
        "--protocol": lambda: random.choice(["rest", "walk", "run", "bruce", "x"]),
        "--inputs": lambda: random.choice(files),
        "--batch": lambda: random.choice(files),
        "--integrator": lambda: random.choice(["cvodes", "batch", "x"]),
        "--until-steady": lambda: random.choice(["", "1e-3", num()]),
        "--max-beats": lambda: random.choice(["5", num()]),
        "--reading-every": lambda: random.choice(["5", num()]),
        "--max-output": lambda: random.choice(["0.001", "4", num()]),
        "--force": None,
    }
    for k in random.sample(list(opts), random.randint(0, 5)):
        a += [k] if opts[k] is None else [k, opts[k]()]
    if "--beats" not in a and "--duration" not in a and random.random() < 0.8:
        a += ["--duration", "3"]  # keep most runs short
    if "--until-steady" in a and "--max-beats" not in a:
        a += ["--max-beats", "5"]  # the default 2000 beats is a legitimately long run, not a hang
    return a


def toml_config(tmp, files):
    """A study config: a valid small one, then random edits of keys and values."""
    model = random.choice(["open-loop", "closed-loop"])
    lines = [f'model = "{model}"', f"seed = {random.choice(['1', '7', num()])}"]
    if model == "closed-loop":
        lines += ["[protocol]", f'builtin = "{random.choice(["rest", "walk", "x"])}"',
                  f"duration_s = {random.choice(['10', '5', num()])}"]
    lines += ["[parameters]"]
    for p in random.sample(["K_Sao", "R_Sar", "Tsys", "K2", "G_R"], random.randint(1, 2)):
        lines.append(f"{p} = [{random.choice(['4e8', '0.3', '2.0', num()])}, {random.choice(['5e8', '0.6', '6.0', num()])}]")
    design = random.choice(["lhs", "sobol", "morris", "grid", "x"])
    lines += ["[design]", f'type = "{design}"']
    if design in ("lhs", "sobol"):
        lines.append(f"N = {random.choice(['2', '4', '100000000', num()])}")
    if design == "morris":
        lines += [f"r = {random.choice(['2', num()])}", f"levels = {random.choice(['4', '3', num()])}"]
    if design == "grid":
        lines.append(f"levels = {random.choice(['2', '100000', num()])}")
    lines += ["[[outputs]]", f'kind = "{random.choice(["sbp", "peak_sbp", "dbp", "range", "x"])}"']
    text = "\n".join(lines) + "\n"
    if random.random() < 0.3:  # byte-level damage
        b = bytearray(text, "utf-8")
        for _ in range(random.randint(1, 4)):
            b[random.randrange(len(b))] = random.randrange(256)
        text = bytes(b).decode("utf-8", "replace")
    p = os.path.join(tmp, f"fuzz_{random.randrange(10**9)}.toml")
    with open(p, "w") as f:
        f.write(text)
    return p


def study_args(tmp, files):
    a = ["study", "--config", random.choice([toml_config(tmp, files), toml_config(tmp, files), random.choice(files)])]
    if random.random() < 0.3:
        a.append("--resume")
    if random.random() < 0.2:
        a += ["--batch", num()]
    return a


def other_args(tmp, files):
    kind = random.choice(["baroreflex", "tune", "plot", "fit", "import"])
    if kind == "baroreflex":
        return ["baroreflex", "--bp", random.choice(files), "--sample-every", random.choice(["1", num()])]
    if kind == "tune":
        return ["tune", "--config", random.choice(files)]
    if kind == "plot":
        return ["plot", random.choice(files)]
    if kind == "fit":
        return ["fit", "--cohort", random.choice(files), "--model", random.choice(["closed-loop", "controller", "x"]),
                "--free", random.choice(["K2", "K2,T1", "K_XX", ""])]
    return ["import", "wfdb", random.choice(files)[:-4]]


def one_error_line(err, code):
    """Progress lines may come first; the error is the last line and the only one of its kind."""
    lines = err.rstrip("\n").split("\n")
    prefix = "cvsid: error: " if code == 2 else ("cvsid: library error: ", "cvsid: internal error: ")
    errors = [ln for ln in lines if ln.startswith(("cvsid: error: ", "cvsid: library error: ", "cvsid: internal error: "))]
    return err.endswith("\n") and lines[-1].startswith(prefix) and len(errors) == 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--cvsid", default=os.path.join(here, "..", "build", "cli", "cvsid"))
    ap.add_argument("--seconds", type=float, default=180)
    ap.add_argument("--timeout", type=float, default=60)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    random.seed(a.seed)
    tmp = tempfile.mkdtemp(prefix="cvsid_fuzz_")
    # Inputs of every kind: good CSVs, bad ones, a FIFO, /dev/zero, a directory, a results file.
    files = []

    def put(name, text):
        p = os.path.join(tmp, name)
        with open(p, "w") as f:
            f.write(text)
        files.append(p)

    put("inputs.csv", "time_s,hr_bpm,workload\n0,70,0\n20,90,0.5\n")
    put("late.csv", "time_s,hr_bpm,workload\n100,70,0\n120,70,0\n")
    put("bp.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n10,125,82\n")
    put("rows.csv", "instance_id,K_Sao\na,4.44e8\nb,1e300\n")
    put("bad.csv", "time_s,hr_bpm\n0,nan\n")
    put("empty.csv", "")
    put("text.toml", 'model = "open-loop"\n')
    os.mkfifo(os.path.join(tmp, "fifo.csv"))
    files += [os.path.join(tmp, "fifo.csv"), "/dev/zero", tmp, os.path.join(tmp, "missing.csv")]
    res = os.path.join(tmp, "prev.h5")
    subprocess.run([a.cvsid, "simulate", "--model", "open-loop", "--beats", "2", "--out", res],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=a.timeout)
    files.append(res)

    tried = collections.Counter()
    codes = collections.Counter()
    failures = []
    t_end = time.time() + a.seconds
    n = 0
    while time.time() < t_end:
        n += 1
        gen = random.choice([simulate_args, simulate_args, study_args, other_args])
        args = gen(tmp, files)
        out = os.path.join(tmp, f"out_{n}.h5")
        r_out = random.random()
        if r_out < 0.1:
            out = random.choice(files)  # an input, a FIFO, a directory, a results file
        elif r_out < 0.2:
            out = res
        if args[0] != "plot":
            args += ["--out", out]
        else:
            args += ["--out", os.path.join(tmp, f"png_{n}")]
        if random.random() < 0.05:
            args.insert(random.randrange(1, len(args) + 1), random.choice(["--", "-", "--nope", "--threads", "0"]))
        if random.random() < 0.1:
            args = ["--threads", random.choice(["1", "2", "0", num()])] + args
        tried[args[0] if not args[0].startswith("-") else args[2]] += 1
        target = args[args.index("--out") + 1] if "--out" in args else None
        # A run killed earlier (SIGKILL) may leave a stale lock file; only new leftovers count.
        before = {x for x in ((target + ".tmp", target + ".lock") if target else ()) if os.path.exists(x)}
        try:
            p = subprocess.run([a.cvsid] + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               timeout=a.timeout, cwd=tmp)
        except subprocess.TimeoutExpired:
            failures.append(("hang", args, ""))
            codes["hang"] += 1
            continue
        code = p.returncode
        codes[code] += 1
        err = p.stderr.decode("utf-8", "replace")
        why = None
        if code < 0:
            why = f"killed by signal {-code}"
        elif code not in (0, 2, 3):
            why = f"exit {code}"
        elif code in (2, 3) and not one_error_line(err, code):
            why = "does not end in exactly one 'cvsid: error:' / 'cvsid: library error:' line"
        elif code == 0 and args[0] != "plot" and "--out" in args:
            target = args[args.index("--out") + 1]
            if os.path.isfile(target):
                try:
                    h5py.File(target, "r").close()
                except OSError as e:
                    why = f"unreadable --out ({e})"
        if why is None and target:
            for leftover in (target + ".tmp", target + ".lock"):
                if os.path.exists(leftover) and leftover not in before:
                    why = f"left {leftover} behind"
        if why:
            failures.append((why, args, err.strip()[:300]))
        # Clear outputs (keep the prepared inputs).
        for f in os.listdir(tmp):
            if f.startswith(("out_", "png_")) or f.endswith(".part"):
                pth = os.path.join(tmp, f)
                shutil.rmtree(pth) if os.path.isdir(pth) else os.remove(pth)
    for why, args, err in failures:
        print(f"FAIL {why}: cvsid {' '.join(repr(x) if ' ' in x or not x else x for x in args)}\n     {err}")
    print(f"fuzz_cli: {n} runs in {a.seconds:.0f} s (seed {a.seed}); by command: "
          + ", ".join(f"{k} {v}" for k, v in sorted(tried.items())))
    print("fuzz_cli: exit codes: " + ", ".join(f"{k}: {v}" for k, v in sorted(codes.items(), key=str)))
    print(f"fuzz_cli: {len(failures)} run(s) broke a rule")
    shutil.rmtree(tmp, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
