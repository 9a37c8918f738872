#!/usr/bin/env python3
"""Fails when the files of a crate import each other in a circle.

For every crate under crates/, each source file (a module) is a node; a file that names
`crate::m` (in a `use` or a path) points at module `m` (its file `m.rs` or folder `m/`). Tests
(`#[cfg(test)]` modules and tests/) are left out. Prints every circle found and exits 1, or
prints the number of files and edges checked and exits 0.

    scripts/import-circles.py [CRATES_DIR]
"""
import pathlib
import re
import sys

root = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent / "crates"
group_re = re.compile(r"\buse\s+crate::\{([^;]*)\}", re.S)
circles = []
files = edges = 0
for src in sorted(root.glob("*/src")):
    mods = {}

    def node(parts):
        """The file a module path names: `a/b` when `a/b.rs` (or `a/b/`) exists, else `a`."""
        if len(parts) > 1 and ((src / parts[0] / (parts[1] + ".rs")).exists() or (src / parts[0] / parts[1]).is_dir()):
            return parts[0] + "/" + parts[1]
        return parts[0]

    for f in src.rglob("*.rs"):
        rel = f.relative_to(src)
        if rel.parts[0] == "bin":
            continue
        me = "/".join(rel.with_suffix("").parts).removesuffix("/mod")
        if me in ("lib", "main"):
            continue
        text = f.read_text()
        cut = text.find("#[cfg(test)]")
        if cut >= 0:
            text = text[:cut]
        text = re.sub(r"//[^\n]*", "", text)
        paths = [m.split("::") for m in re.findall(r"\bcrate::([a-z_][a-z0-9_]*(?:::[a-z_][a-z0-9_]*)?)", text)]
        for g in group_re.findall(text):
            paths += [n.strip().split("::") for n in g.split(",") if n.strip() and n.strip()[0].islower()]
        parent = me.split("/")[0] if "/" in me else None
        if parent:
            for m in re.findall(r"\bsuper::([a-z_][a-z0-9_]*)", text):
                paths.append([parent, m])
        deps = {node(p) for p in paths if p and p[0]}
        mods.setdefault(me, set()).update(d for d in deps if d != me)
        files += 1
    graph = {m: {n for n in deps if n in mods} for m, deps in mods.items()}
    edges += sum(len(v) for v in graph.values())
    # Tarjan's strongly connected components
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    for comp in out:
        circles.append(f"{src.parent.name}: {' <-> '.join(comp)}")
if circles:
    print("import circles between the files of a crate:")
    for c in circles:
        print("  " + c)
    sys.exit(1)
print(f"no import circle: {files} files, {edges} imports between modules of the same crate")
