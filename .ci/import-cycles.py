#!/usr/bin/env python3
"""Finds import circles among the files of each crate under daemon/.

A file imports another when it names it in a `use crate::…` / `use super::…`
path (or a `crate::a::b` path in code); a module's face (mod.rs) counts as
its own file. Prints every strongly connected set of more than one file and
exits 1 if there is one.
"""
import os, re, sys

def module_of(crate_src, path):
    rel = os.path.relpath(path, crate_src)[:-3].split(os.sep)
    if rel[-1] in ("mod", "lib", "main"):
        rel = rel[:-1]
    return tuple(rel)

def files(crate_src):
    out = {}
    for root, _, names in os.walk(crate_src):
        for n in names:
            if n.endswith(".rs"):
                p = os.path.join(root, n)
                out[module_of(crate_src, p)] = p
    return out

def strip_tests(text):
    i = text.find("#[cfg(test)]")
    return text if i < 0 else text[:i]

def edges(crate_src):
    mods = files(crate_src)
    graph = {m: set() for m in mods}
    for m, p in mods.items():
        text = strip_tests(open(p).read())
        here = m  # `super` is the parent of the file's own module
        paths = re.findall(r"(?<![\w:])((?:\w+)(?:::\w+)+)", text)
        paths += re.findall(r"(?<![\w:])((?:\w+)(?:::\w+)*)::\{", text)  # `use super::{a, b}`
        for path in paths:
            parts = path.split("::")
            base = list(here)
            if parts[0] == "crate":
                base, parts = [], parts[1:]
            elif parts[0] != "super" and tuple(base + parts[:1]) not in mods:
                continue  # another crate, or not a module path
            while parts and parts[0] == "super":
                base, parts = base[:-1], parts[1:]
            target = tuple(base + parts)
            while target and target not in mods:
                target = target[:-1]
            if target != m and target in mods and target != ():
                graph[m].add(target)
            elif target == () and m != ():
                pass  # the crate root re-exports nothing the others need
    return graph

def sccs(graph):
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    def visit(v):
        index[v] = low[v] = counter[0]; counter[0] += 1
        stack.append(v); on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v: break
            out.append(comp)
    for v in graph:
        if v not in index:
            visit(v)
    return [c for c in out if len(c) > 1]

bad = False
root = os.path.join(os.path.dirname(__file__), "..", "daemon")
for crate in sorted(os.listdir(root)):
    src = os.path.join(root, crate, "src")
    if not os.path.isdir(src):
        continue
    for comp in sccs(edges(src)):
        bad = True
        print(f"{crate}: import circle: " + " → ".join("::".join(c) or "lib" for c in comp))
    if not bad:
        print(f"{crate}: no import circle")
sys.exit(1 if bad else 0)
