#!/usr/bin/python3
"""Every command the documentation cites runs as shown, at the level that can be checked quickly.

    check_docs.py SOURCE_DIR CVSID_EXE CTEST_EXE BUILD_DIR

Reads README.md, docs/*.md and the folder READMEs (every git-tracked *.md but CHANGELOG.md) and
extracts, from code blocks and `inline code`:
  - `cvsid ...` commands: each is run from SOURCE_DIR with CVSID_PARSE_ONLY=1, which makes cvsid
    parse and check the whole command line (subcommand, options, value types, ranges,
    requirements, exclusions) and run nothing; it must exit 0. Inline spans count as commands
    when they have --out, --help or --version (else they name a command in prose). Synopses (they
    contain `[`, `|` or `...` outside quotes, or an upper-case placeholder such as FILE.csv)
    are skipped and counted.
  - `ctest -R PATTERN` citations (placeholders such as PATTERN or <name> are skipped):
    `ctest -N -R PATTERN` in BUILD_DIR must list at least one test.
Fails (exit 1) listing file, line and command of every failure; prints what it checked.
"""
import os
import re
import shlex
import subprocess
import sys


def doc_files(src):
    try:
        out = subprocess.run(["git", "-C", src, "ls-files", "*.md"], check=True, capture_output=True, text=True).stdout
        files = out.split()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: walk the tree
        files = []
        for root, dirs, names in os.walk(src):
            dirs[:] = [d for d in dirs if not d.startswith(".") and not d.startswith("build")]
            files += [os.path.relpath(os.path.join(root, n), src) for n in names if n.endswith(".md")]
    return sorted(f for f in files if os.path.basename(f) != "CHANGELOG.md")


def code_lines(text):
    """(line number, code, in_block) for every line of a fenced or indented code block, and every
    inline `code` span elsewhere; backslash continuations are joined."""
    out = []
    lines = text.split("\n")
    fenced = False
    pending, pending_no = "", 0
    for no, line in enumerate(lines, 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        is_block = fenced or (line.startswith("    ") and line.strip())
        if is_block:
            code = line.strip()
            if code.startswith("$ "):
                code = code[2:]
            if pending:
                code, no = pending + " " + code, pending_no
                pending = ""
            if code.endswith("\\"):
                pending, pending_no = code[:-1].rstrip(), no
                continue
            out.append((no, code, True))
        else:
            out += [(no, m, False) for m in re.findall(r"`([^`]+)`", line)]
    return out


def strip_comment(cmd):
    # A `#` that starts a word begins a shell comment.
    return re.split(r"(?:^|\s)#", cmd, maxsplit=1)[0].strip()


def is_synopsis(args):
    for a in args:
        if "[" in a or "|" in a or "..." in a or "…" in a:
            return True
        if re.fullmatch(r"[A-Z][A-Z0-9_]*(\.[a-z0-9]+)?", a):  # FILE.csv, RECORD, N
            return True
    return False


def main():
    src, exe, ctest, build = sys.argv[1:5]
    env = dict(os.environ, CVSID_PARSE_ONLY="1")
    failures, ran, skipped, patterns = [], 0, 0, 0
    for rel in doc_files(src):
        with open(os.path.join(src, rel), encoding="utf-8") as f:
            text = f.read()
        for no, code, in_block in code_lines(text):
            for piece in re.split(r"\s*(?:&&|;)\s*", strip_comment(code)):
                try:
                    words = shlex.split(piece)
                except ValueError:
                    continue
                # `mpirun -np 2 cvsid ...`, `srun ... cvsid ...`: check the cvsid part.
                if "cvsid" in words and words[0] != "cvsid" and words[0] in ("mpirun", "srun", "mpiexec"):
                    words = words[words.index("cvsid"):]
                if words[:1] == ["cvsid"] or (words and words[0].endswith("/cvsid") and "build" in words[0]):
                    args = words[1:]
                    # Inline text names commands (`cvsid fit`, `cvsid simulate --model controller`);
                    # an inline span is an invocation when it writes (--out) or asks --help/--version.
                    mention = not in_block and not ({"--out", "--help", "--version"} & set(args))
                    if not args or mention or is_synopsis(args):
                        skipped += 1
                        continue
                    r = subprocess.run([exe] + args, cwd=src, env=env, capture_output=True, text=True)
                    ran += 1
                    if r.returncode != 0:
                        failures.append(f"{rel}:{no}: `{piece}` does not parse (exit {r.returncode}): "
                                        f"{(r.stderr or r.stdout).strip().splitlines()[-1:]}")
                if words[:1] == ["ctest"] and "-R" in words:
                    i = words.index("-R")
                    if i + 1 >= len(words):
                        failures.append(f"{rel}:{no}: `{piece}`: -R without a pattern")
                        continue
                    pattern = words[i + 1]
                    if re.fullmatch(r"[A-Z][A-Z0-9_]*", pattern) or "<" in pattern:  # PATTERN, <name>
                        skipped += 1
                        continue
                    patterns += 1
                    r = subprocess.run([ctest, "-N", "-R", pattern], cwd=build, capture_output=True, text=True)
                    m = re.search(r"Total Tests:\s*(\d+)", r.stdout)
                    if r.returncode != 0 or not m or int(m.group(1)) == 0:
                        failures.append(f"{rel}:{no}: `ctest -R {pattern}` matches no test")
    print(f"check_docs: {ran} cvsid commands parsed, {skipped} synopses, placeholders and prose mentions skipped, "
          f"{patterns} ctest -R patterns checked")
    for f in failures:
        print(f)
    return 1 if failures or ran == 0 else 0


if __name__ == "__main__":
    sys.exit(main())
