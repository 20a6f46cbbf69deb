#!/usr/bin/env python3
"""The layer order of include/strata (DESIGN.md, "Layers"), checked.

    scripts/check_layers.py [PROJECT_DIR]

A header in a layer folder may include headers of its own folder and of the
folders before it in LAYERS, never one after it; the headers at the top of
include/strata (strata.hpp, io.hpp, ...) are umbrellas and belong to no
layer, and no layer header may include one. No two headers may include each
other, directly or through others. Prints each violation and exits 1 if there
is any; prints a one-line summary either way. ctest runs it (test `layers`).
"""
import os
import re
import sys

# DESIGN.md's table, bottom layer first.
LAYERS = ["core", "autograd", "ops", "testing", "attention", "sparse", "nn", "optim", "io", "train", "distributed",
          "precompiled"]
INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"')


def headers(root):
    for folder, _, files in os.walk(root):
        for name in sorted(files):
            if name.endswith(".hpp"):
                yield os.path.normpath(os.path.join(folder, name))


def layer_of(root, path):
    parts = os.path.relpath(path, root).split(os.sep)
    return parts[0] if len(parts) > 1 else None


def find_cycles(graph):
    """Groups of headers that reach each other (strongly connected, more than one)."""
    order, low, on_stack, stack, groups = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        order[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in order:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], order[w])
        if low[v] == order[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    sys.setrecursionlimit(20000)
    for v in sorted(graph):
        if v not in order:
            visit(v)
    return groups


def main():
    project = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    root = os.path.normpath(os.path.join(project, "include", "strata"))
    graph = {}
    for h in headers(root):
        with open(h, errors="replace") as f:
            graph[h] = [os.path.normpath(os.path.join(os.path.dirname(h), m.group(1)))
                        for m in map(INCLUDE.match, f) if m]
    problems = []
    for h, targets in sorted(graph.items()):
        mine = layer_of(root, h)
        for t in targets:
            theirs = layer_of(root, t)
            rel_h, rel_t = os.path.relpath(h, root), os.path.relpath(t, root)
            if mine is None:
                continue  # an umbrella may include anything
            if mine not in LAYERS:
                problems.append(f"{rel_h}: folder '{mine}' is not in the layer table")
                break
            if theirs is None:
                problems.append(f"{rel_h} ({mine}) includes the umbrella {rel_t}")
            elif theirs not in LAYERS:
                problems.append(f"{rel_h} includes {rel_t}, whose folder '{theirs}' is not in the layer table")
            elif LAYERS.index(theirs) > LAYERS.index(mine):
                problems.append(f"{rel_h} ({mine}) includes {rel_t} ({theirs}), a layer above it")
    cycles = find_cycles(graph)
    for group in cycles:
        problems.append("include cycle: " + " -> ".join(os.path.relpath(g, root) for g in group))
    for p in problems:
        print(p)
    upward = len(problems) - len(cycles)
    print(f"check_layers: {len(graph)} headers, {upward} include(s) against the layer order, {len(cycles)} cycle(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
