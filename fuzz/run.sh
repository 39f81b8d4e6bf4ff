#!/usr/bin/env bash
# Builds the libFuzzer harnesses of cvsid_data with clang++ (ASan + UBSan) and runs each one.
#   bash fuzz/run.sh [SECONDS] [HARNESS...]      default: 60 s each, harnesses csv and wfdb
# Builds into build-fuzz/ (objects of data/*.cpp once, then one binary per harness). The seed
# corpus fuzz/corpus/<h>/ is read, never written; new inputs go to fuzz/corpus-run/<h>/ and
# crash/leak/timeout reproducers to build-fuzz/ (both git-ignored). Exits non-zero on the first
# finding; reproduce with: build-fuzz/fuzz_<h> build-fuzz/crash-...
set -euo pipefail
secs=${1:-60}
shift || true
harnesses=("$@")
[ ${#harnesses[@]} -gt 0 ] || harnesses=(csv wfdb)
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=$root/build-fuzz
cxx=${CXX_FUZZ:-clang++}
flags=(-std=c++20 -g -O1 -Wall -Wextra -fno-omit-frame-pointer -fno-sanitize-recover=all -I"$root")
read -r -a flac_cflags <<<"$(pkg-config --cflags flac)"  # libFLAC (WFDB formats 508/516/524)
read -r -a flac_libs <<<"$(pkg-config --libs flac)"
mkdir -p "$build/obj"

objs=()
for src in "$root"/data/*.cpp; do
  obj=$build/obj/$(basename "${src%.cpp}").o
  if [ ! -f "$obj" ] || [ "$src" -nt "$obj" ] || [ -n "$(find "$root/data" "$root/base" -name '*.hpp' -newer "$obj" 2>/dev/null)" ]; then
    "$cxx" "${flags[@]}" "${flac_cflags[@]}" -fsanitize=fuzzer-no-link,address,undefined -c "$src" -o "$obj"
  fi
  objs+=("$obj")
done

for h in "${harnesses[@]}"; do
  echo "== fuzz_$h: build"
  "$cxx" "${flags[@]}" -fsanitize=fuzzer,address,undefined "$root/fuzz/fuzz_$h.cpp" "${objs[@]}" "${flac_libs[@]}" -o "$build/fuzz_$h"
  work=$root/fuzz/corpus-run/$h
  mkdir -p "$work"
  dict=()
  [ -f "$root/fuzz/$h.dict" ] && dict=(-dict="$root/fuzz/$h.dict")
  echo "== fuzz_$h: run ${secs} s"
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$build/fuzz_$h" -max_total_time="$secs" -max_len=8192 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$build/" "${dict[@]}" "$work" "$root/fuzz/corpus/$h"
done
echo "== fuzz: no findings"
