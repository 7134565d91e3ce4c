#!/usr/bin/env python3
"""Fails when the modules of a crate import each other in a cycle.

Builds, per crate, the graph of its top-level modules from the `crate::x`
paths each one uses outside its test module, and looks for cycles. Run by
scripts/test.sh, so a cycle fails CI.
"""
import os
import re
import sys

top = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
crates = {}
for root, dirs, files in os.walk(top):
    # vendor/: third-party crates (vendor/README.md), not ours to arrange.
    dirs[:] = [d for d in dirs if d not in ("target", ".git", "node_modules", "vendor")]
    if "/src" not in root + "/":
        continue
    for f in files:
        if not f.endswith(".rs"):
            continue
        path = os.path.join(root, f)
        crate, rel = path.split("/src/", 1)
        module = rel[:-3].split("/")[0]
        if module in ("lib", "main"):
            continue
        text = open(path, encoding="utf-8").read()
        text = re.split(r"#\[cfg\(test\)\]", text)[0]
        uses = set(re.findall(r"crate::([a-z_][a-z0-9_]*)", text))
        # `use crate::{a, b::c}`: every name at the top of the group.
        for group in re.findall(r"crate::\{([^}]*)\}", text):
            uses.update(re.findall(r"(?:^|,)\s*([a-z_][a-z0-9_]*)", group))
        # In a top-level module file, `super::x` is the crate's module x.
        if "/" not in rel:
            uses.update(re.findall(r"super::([a-z_][a-z0-9_]*)", text))
            for group in re.findall(r"super::\{([^}]*)\}", text):
                uses.update(re.findall(r"(?:^|,)\s*([a-z_][a-z0-9_]*)", group))
        uses -= {module, "self"}
        crates.setdefault(crate, {}).setdefault(module, set()).update(uses)

cycles = []
for crate, graph in sorted(crates.items()):
    def reaches(a, b, seen):
        if a == b:
            return True
        for n in graph.get(a, ()):
            if n not in seen:
                seen.add(n)
                if reaches(n, b, seen):
                    return True
        return False

    for m, uses in sorted(graph.items()):
        for d in sorted(uses):
            if d in graph and reaches(d, m, {d}):
                cycles.append(f"{os.path.relpath(crate, top)}: {m} -> {d} -> ... -> {m}")
modules = sum(len(g) for g in crates.values())
for c in cycles:
    print("import cycle:", c)
print(f"module-cycles: {len(crates)} crates, {modules} modules, {len(cycles)} cycles")
sys.exit(1 if cycles else 0)
