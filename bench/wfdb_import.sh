#!/usr/bin/env bash
# Times `cvsid import wfdb` on a synthetic single-channel ABP record (default 24 h at 125 Hz,
# 10.8 M samples) written by an encoder of this script (numpy, independent of the reader):
# format 212 (default) or 16.
#   bench/wfdb_import.sh [--build DIR] [--hours H] [--format 212|16]
# Prints the wall and CPU time of the import to a CSV (--out), to a cohort (--cohort-dir), to a
# signals file (--signals: every decoded sample and the judged beats, /record) and to both.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
src=$(dirname "$here")
build=$src/build
hours=24
format=212
while [ $# -gt 0 ]; do
  case $1 in
    --build) build=$2; shift 2 ;;
    --hours) hours=$2; shift 2 ;;
    --format) format=$2; shift 2 ;;
    *) echo "wfdb_import.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
exe=$build/cli/cvsid
[ -x "$exe" ] || { echo "wfdb_import.sh: $exe not built (cmake --build $build --target cvsid)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

/usr/bin/python3 - "$work" "$hours" "$format" <<'EOF'
import sys, numpy as np
work, hours, fmt = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
fs = 125
n = int(hours * 3600 * fs)
t = np.arange(n) / fs
# ABP-like pulses: HR drifting 60-90 bpm, 120/75 mmHg, quarter-sine rise, exponential fall.
hr = 75 + 15 * np.sin(2 * np.pi * t / 3600)
phase = np.cumsum(hr / 60 / fs) % 1.0
T = 60 / hr
ph = phase * T
shape = np.where(ph < 0.12, np.sin(np.pi / 2 * ph / 0.12), np.exp(-(ph - 0.12) / 0.3))
p = 75 + 45 * shape + np.random.default_rng(1).normal(0, 0.3, n)
gain, base = 20, -1600  # adu per mmHg, baseline: the MIMIC ABP calibration
adu = np.clip(np.round(p * gain + base), -2047, 2047).astype(np.int64)
if fmt == 212:
    a = adu & 0xFFF
    if n % 2:
        a = np.append(a, 0)
    s0, s1 = a[0::2], a[1::2]
    b = np.empty((len(s0), 3), np.uint8)
    b[:, 0] = s0 & 0xFF
    b[:, 1] = ((s0 >> 8) & 0x0F) | (((s1 >> 8) & 0x0F) << 4)
    b[:, 2] = s1 & 0xFF
    data = b.tobytes()[: (n * 3 + 1) // 2]
elif fmt == 16:
    data = adu.astype("<i2").tobytes()
else:
    sys.exit("format must be 212 or 16")
open(f"{work}/syn.dat", "wb").write(data)
chk = int(adu.sum()) % 65536
chk = chk - 65536 if chk > 32767 else chk
open(f"{work}/syn.hea", "w").write(
    f"syn 1 {fs} {n}\nsyn.dat {fmt} {gain}({base})/mmHg 12 0 {adu[0]} {chk} 0 ABP\n")
print(f"wfdb_import.sh: wrote {n} samples ({hours} h at {fs} Hz), format {fmt}, {len(data)} bytes")
EOF

run() {
  local label=$1
  shift
  /usr/bin/time -f "$label: %e s wall, %U s user, %S s sys, %M KB max RSS" "$exe" import wfdb "$work/syn" "$@" 2>&1 |
    grep -v "^cvsid import wfdb: patient"
}
run "import to CSV   " --out "$work/beats.csv"
run "import to cohort" --cohort-dir "$work/cohort" --age 60 --sex M
run "import to signals" --signals "$work/signals.h5"
run "signals + CSV   " --signals "$work/signals2.h5" --out "$work/beats2.csv"
echo "wfdb_import.sh: signals file $(stat -c %s "$work/signals.h5") bytes"
echo "wfdb_import.sh: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%Y-%m-%d)"
