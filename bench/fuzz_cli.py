#!/usr/bin/python3
"""Fuzz the cvsid command line and its TOML configs for a while and report what was tried.

Every run must end in exit 0, 2 or 3; a 2 or 3 with exactly one error line, the last on stderr
("cvsid: error: ..." / "cvsid: library error: ..."; progress lines may precede it); never a signal, never a hang (a run longer
than --timeout counts as a hang); a run that exits 0 leaves an --out that h5py opens; no run
leaves "<out>.tmp" or "<out>.lock" behind; no message quotes a file the run was not given to
read (a manifest naming /etc/passwd); a non-finite number given to a numeric option never exits 0.

Commands: simulate (all models, --batch), baroreflex, study (TOML configs with random edits,
[covariate_model] formulas), tune, plot, import, and fit: per patient and --population with
--random, --fixed, --covariates (formulas, nested ones included), --candidates, manifests whose
rows name special files (/dev/zero, a FIFO, a directory, files outside the manifest's folder,
missing files); --resume is added to any fit or study, and a second run of the same command with
--resume follows some runs (its rules are the same).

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
# Options whose value is a number that must be finite (--until may be inf: the whole record).
NUMERIC = {"--beats", "--duration", "--sample-every", "--record-beats", "--rtol", "--atol", "--until-steady", "--max-beats",
           "--reading-every", "--max-output", "--sigma", "--max-iterations", "--multistart"}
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


def tune_config(tmp):
    """A small tune.toml (two grid points) whose simulation numbers are sometimes absurd."""
    ref = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "sets", "thesis", "tmt.csv")
    sim = {"sample_every_s": "1.0", "rtol": "1e-6", "atol": "1e-6"}
    for key in random.sample(sorted(sim) + ["duration_s"], random.randint(0, 2)):
        sim[key] = random.choice(["1e-300", "inf", "nan", "0", "-1", "1e300", "1", "100000"])
    text = f'[reference]\nfile = "{ref}"\n[simulation]\n' + "".join(f"{k} = {v}\n" for k, v in sim.items())
    text += "[grid]\nalpha = [5, 10]\n"
    p = os.path.join(tmp, f"tune_{random.randrange(10**9)}.toml")
    with open(p, "w") as f:
        f.write(text)
    return p


def study_args(tmp, files):
    cfg = toml_config(tmp, files)
    if random.random() < 0.2:  # a covariate model over age and sex (studies/README.md)
        with open(cfg, "a") as f:
            f.write(f'[covariate_model]\nK_Sao = "{formula()}"\n')
    a = ["study", "--config", random.choice([cfg, toml_config(tmp, files), random.choice(files)])]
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
        return ["tune", "--config", random.choice(files + [tune_config(tmp)])]
    if kind == "plot":
        return ["plot", random.choice(files)]
    if kind == "fit":
        return ["fit", "--cohort", random.choice(files), "--model", random.choice(["closed-loop", "controller", "x"]),
                "--free", random.choice(["K2", "K2,T1", "K_XX", ""])]
    return ["import", "wfdb", random.choice(files)[:-4]]


def formula():
    """A covariate formula over age and sex_female: valid ones, nonsense, a deeply nested one."""
    r = random.random()
    if r < 0.1:
        d = random.choice([50, 2000, 10000])
        return "(" * d + "age" + ")" * d
    return random.choice(["age", "sex", "age, sex", "age*sex_female", "log(age)", "(age-40)/10", "exp(age)", "age^2",
                          "agee", "", ",", "age,,sex", "1/0", "sex_female/age", num()])


def covariates():
    return ";".join(f"{random.choice(['K2', 'k_w', 'T1', ''])}: {formula()}" for _ in range(random.randint(1, 2)))


def manifest(tmp, files, synth):
    """A cohort manifest in tmp: rows of the bundled synthetic patients (copied beside it), and
    rows naming special files: /dev/zero, a FIFO, a directory, files outside the folder, missing."""
    special = ["/dev/zero", os.path.join(tmp, "fifo.csv"), tmp, "../../etc/passwd", "/etc/passwd",
               os.path.join(tmp, "missing.csv"), os.path.join(synth, "P00100_beat.csv")]
    rows = ["patient_id,age,sex,inputs,measurements,site" + random.choice(["", ",sigma_mmHg"])]
    sigma = "," + random.choice(["3", "1e308", "inf", "0", "-1", "450", ""]) if "sigma" in rows[0] else ""
    for k in range(random.randint(1, 3)):
        pid = f"P0010{k}"
        inputs, meas = f"{pid}_inputs.csv", f"{pid}_beat.csv"
        if random.random() < 0.3:
            inputs = random.choice(special)
        if random.random() < 0.3:
            meas = random.choice(special)
        rows.append(f"{pid},{40 + k},{random.choice('MF')},{inputs},{meas},ao{sigma}")
    p = os.path.join(tmp, f"cohort_{random.randrange(10**9)}.csv")
    with open(p, "w") as f:
        f.write("\n".join(rows) + "\n")
    return p


def fit_args(tmp, files, synth):
    """Per-patient and population fits, short (--until 10), with options that apply and ones that do not."""
    a = ["fit", "--cohort", random.choice([manifest(tmp, files, synth), manifest(tmp, files, synth), random.choice(files)])]
    a += ["--until", random.choice(["10", "10", "5", num()])]
    population = random.random() < 0.5
    if population:
        if random.random() < 0.9:
            a.append("--population")
        a += ["--random", random.choice(["K2", "K2", "K2,T1", "K_XX", "", "alpha"])]
        if random.random() < 0.3:
            a += ["--fixed", random.choice(["k_w", "k_v", "K2", "", "k_w,k_v"])]
        if random.random() < 0.4:
            a += ["--covariates", covariates()]
        if random.random() < 0.3:
            a += ["--candidates", random.choice(["K2; K2,k_w", ";;", " ", "K2", "k_w", "K2,k_w;K2,k_v", num()])]
    else:
        a += ["--model", random.choice(["closed-loop", "closed-loop", "controller", "x"]),
              "--free", random.choice(["K2", "K2,T1", "K_XX", "", "alpha"])]
        if random.random() < 0.2:  # population options without --population are refused
            a += [random.choice(["--random", "--fixed", "--covariates", "--candidates"]), "K2"]
    opts = {
        "--sigma": lambda: random.choice(["3", num()]),
        "--rtol": lambda: random.choice(["1e-5", num()]),
        "--atol": lambda: random.choice(["1e-5", num()]),
        "--bounds": lambda: random.choice(["K2=1:10", "K2=1:0.1", "K2=0:1", "K2=" + num() + ":" + num()]),
        "--set": lambda: random.choice(PARAMS) + "=" + num(),
        "--max-iterations": lambda: random.choice(["1", "2", num()]),
        "--multistart": lambda: random.choice(["1", num()]),
        "--allow-outside-files": None,
        "--force": None,
    }
    for k in random.sample(list(opts), random.randint(0, 3)):
        a += [k] if opts[k] is None else [k, opts[k]()]
    if "--max-iterations" not in a:
        a += ["--max-iterations", "2"]  # keep the fits short: a legitimately long fit is not a hang
    if random.random() < 0.3:
        a.append("--resume")
    return a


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

    synth = os.path.join(here, "..", "data", "sets", "synthetic")
    for k in range(3):  # the manifests' patients, beside them
        for kind in ("inputs", "beat"):
            shutil.copyfile(os.path.join(synth, f"P0010{k}_{kind}.csv"), os.path.join(tmp, f"P0010{k}_{kind}.csv"))
    with open("/etc/passwd", "rb") as f:  # what a manifest naming ../../etc/passwd must never make appear
        secret = f.readline().strip()

    tried = collections.Counter()
    codes = collections.Counter()
    failures = []

    def check(args):
        """Runs cvsid with args and records a failure if it breaks a rule."""
        target = args[args.index("--out") + 1] if "--out" in args else None
        # A run killed earlier (SIGKILL) may leave a stale lock file; only new leftovers count.
        before = {x for x in ((target + ".tmp", target + ".lock") if target else ()) if os.path.exists(x)}
        try:
            p = subprocess.run([a.cvsid] + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               timeout=a.timeout, cwd=tmp)
        except subprocess.TimeoutExpired:
            failures.append(("hang", args, ""))
            codes["hang"] += 1
            return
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
        elif secret and secret.decode("utf-8", "replace") in err:
            why = "a message quotes a file the run was not given (/etc/passwd)"
        elif code == 0 and any(args[i] in NUMERIC and args[i + 1] in ("inf", "-inf", "nan") for i in range(len(args) - 1)):
            why = "a non-finite value of a numeric option was accepted"
        elif code == 0 and args[0] != "plot" and target:
            if os.path.isfile(target):
                try:
                    h5py.File(target, "r").close()
                except OSError as e:
                    why = f"unreadable --out ({e})"
        if why is None and target and os.path.isfile(target) and secret:
            with open(target, "rb") as f:
                if secret in f.read():
                    why = "--out holds the contents of a file the run was not given (/etc/passwd)"
        if why is None and target:
            for leftover in (target + ".tmp", target + ".lock"):
                if os.path.exists(leftover) and leftover not in before:
                    why = f"left {leftover} behind"
        if why:
            failures.append((why, args, err.strip()[:300]))

    t_end = time.time() + a.seconds
    n = 0
    while time.time() < t_end:
        n += 1
        gen = random.choice([simulate_args, simulate_args, study_args, other_args, fit_args])
        args = gen(tmp, files, synth) if gen is fit_args else gen(tmp, files)
        out = os.path.join(tmp, f"out_{n}.h5")
        r_out = random.random()
        if r_out < 0.1:
            out = random.choice(files + [""])  # an input, a FIFO, a directory, a results file, no name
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
        check(args)
        # --resume of the same run (fit, population fit, study): continues, finds it complete, or refuses.
        if args[0] in ("fit", "study") and random.random() < 0.3:
            tried["resume"] += 1
            check(args + ["--resume"] if "--resume" not in args else args)
        # Clear outputs (keep the prepared inputs).
        for f in os.listdir(tmp):
            if f.startswith(("out_", "png_", "cohort_", "tune_", "fuzz_")) or f.endswith(".part"):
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
