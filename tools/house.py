#!/usr/bin/env python3
"""The house's measures: per module of src/, the file count, the longest file, the longest
function, and the imports that climb to a higher floor.

    python3 tools/house.py [SRC_DIR]           # the table
    python3 tools/house.py --upward [SRC_DIR]  # every upward import, one a line

A module is a top-level entry of src/ (a folder or a lone file). Floors, lowest first:
the foundation (span, diagnostics, units, rng, csv) → syntax → check → plan → run → the
libraries dem, doe, stats, calibrate → report, diagnose → disk (the front ends' file
system) → cli, lsp. An import is counted
for every `crate::X` path in code (not comments) of a module whose floor is below X's.

The listed order is the data flow (spec → plan → run → engine → statistics → reports),
and `run` drives the engine: run → dem/doe/stats/calibrate is the executor calling its
libraries, not a climb. With `--strict` those edges are counted too, as the literal floor
order says; without it, the libraries sit below `run` (they import none of syntax, check,
plan or run — the script checks that and counts it if they do). lsp → cli counts as a
climb although both stand on the top floor: the command line starts the server, not the
other way round.
"""

import os
import re
import sys

FOUNDATION = ["span", "diagnostics", "units", "rng", "csv"]
FLOW = [
    ["syntax"],
    ["check"],
    ["plan"],
    ["run"],
    ["dem", "doe", "stats", "calibrate"],
    ["report", "diagnose"],
    ["disk"],
    ["cli", "lsp"],
]
LIBRARIES = {"dem", "doe", "stats", "calibrate"}
# Same-floor edges that count as climbs: the server is not to reach into the command line
# (`calib lsp` starting the server, cli → lsp, is the one allowed direction).
SIDEWAYS = {("lsp", "cli")}


def floors(strict):
    floor = {m: 0 for m in FOUNDATION}
    for i, group in enumerate(FLOW, start=1):
        for m in group:
            floor[m] = i
    if not strict:
        # the libraries below the spec floors, one step above the foundation
        for m in LIBRARIES:
            floor[m] = 0.5
    return floor


def strip(line, state):
    """The line without comments and string contents; `state` carries an open block comment
    or string across lines."""
    out = []
    i = 0
    while i < len(line):
        if state["block"]:
            j = line.find("*/", i)
            if j < 0:
                return "".join(out)
            state["block"] = False
            i = j + 2
            continue
        if state["string"]:
            if line[i] == "\\":
                i += 2
                continue
            if line[i] == '"':
                state["string"] = False
                out.append('"')
            i += 1
            continue
        if line.startswith("//", i):
            break
        if line.startswith("/*", i):
            state["block"] = True
            i += 2
            continue
        c = line[i]
        if c == "r" and re.match(r'r#*"', line[i:]) and (i == 0 or not line[i - 1].isalnum()):
            m = re.match(r'r(#*)"', line[i:])
            end = '"' + m.group(1)
            j = line.find(end, i + len(m.group(0)))
            if j < 0:
                state["string"] = True  # approximate: raw strings spanning lines
                return "".join(out)
            out.append('""')
            i = j + len(end)
            continue
        if c == '"':
            state["string"] = True
            out.append('"')
            i += 1
            continue
        if c == "'":
            m = re.match(r"'(\\.|[^\\'])'", line[i:])
            if m:
                out.append("' '")
                i += len(m.group(0))
                continue
        out.append(c)
        i += 1
    return "".join(out)


FN = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)")


def scan(path):
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    state = {"block": False, "string": False}
    code = [strip(l, state) for l in lines]
    fns = []
    i = 0
    while i < len(code):
        m = FN.search(code[i])
        if m:
            # the body: from the first `{` after the signature to its match
            depth = 0
            opened = False
            j = i
            col = m.end()
            done = False
            while j < len(code) and not done:
                text = code[j][col:] if j == i else code[j]
                for ch in text:
                    if ch == ";" and not opened and depth == 0:
                        done = True  # a declaration without a body
                        break
                    if ch == "{":
                        depth += 1
                        opened = True
                    elif ch == "}":
                        depth -= 1
                        if opened and depth == 0:
                            done = True
                            break
                if not done:
                    j += 1
            if opened:
                fns.append((j - i + 1, m.group(1), i + 1))
        i += 1
    return len(lines), code, fns


def module_of(rel):
    top = rel.split(os.sep)[0]
    return top[:-3] if top.endswith(".rs") else top


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    strict = "--strict" in sys.argv
    src = args[0] if args else "src"
    floor = floors(strict)
    mods = {}
    upward = []
    for root, _, files in os.walk(src):
        for name in sorted(files):
            if not name.endswith(".rs"):
                continue
            path = os.path.join(root, name)
            rel = os.path.relpath(path, src)
            mod = module_of(rel)
            if mod in ("lib", "main"):
                continue
            n, code, fns = scan(path)
            entry = mods.setdefault(mod, {"files": 0, "file": (0, ""), "fn": (0, "", "", 0)})
            entry["files"] += 1
            if n > entry["file"][0]:
                entry["file"] = (n, rel)
            for length, fname, line in fns:
                if length > entry["fn"][0]:
                    entry["fn"] = (length, fname, rel, line)
            for k, line in enumerate(code):
                for target in re.findall(r"\bcrate::([a-z_][a-z0-9_]*)", line):
                    if target == mod or target not in floor or mod not in floor:
                        continue
                    if floor[target] > floor[mod]:
                        upward.append((mod, target, rel, k + 1, lines_at(path, k)))
                    elif floor[target] == floor[mod] and (mod, target) in SIDEWAYS:
                        upward.append((mod, target, rel, k + 1, lines_at(path, k)))
    if "--upward" in sys.argv:
        for mod, target, rel, line, text in upward:
            print(f"{mod} -> {target}  src/{rel}:{line}  {text.strip()}")
        print(f"{len(upward)} upward import(s)")
        return
    print("| module | files | longest file (lines) | longest function (lines) | upward imports |")
    print("|---|---|---|---|---|")
    order = sorted(mods, key=lambda m: (floor.get(m, 99), m))
    for m in order:
        e = mods[m]
        ups = sum(1 for u in upward if u[0] == m)
        fl, fname, frel, fline = e["fn"]
        print(
            f"| {m} | {e['files']} | {e['file'][1]} ({e['file'][0]}) | "
            f"`{fname}` {frel}:{fline} ({fl}) | {ups} |"
        )
    total = sum(e["files"] for e in mods.values())
    print(f"| all | {total} | | | {len(upward)} |")


_cache = {}


def lines_at(path, k):
    if path not in _cache:
        with open(path, encoding="utf-8") as f:
            _cache[path] = f.read().split("\n")
    return _cache[path][k]


if __name__ == "__main__":
    main()
