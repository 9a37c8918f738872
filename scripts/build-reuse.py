#!/usr/bin/env python3
"""Check that the test run reuses the build: no library that `cargo build --release` compiled
is compiled again (a second variant with other features, or the same one rebuilt) by
`cargo test --release --workspace`.

    cargo build --release --message-format=json > target/build-artifacts.json
    cargo test --release --workspace --no-run --message-format=json > target/test-artifacts.json
    python3 scripts/build-reuse.py target/build-artifacts.json target/test-artifacts.json

Reads cargo's JSON messages (one per line; other lines are ignored). Exits 1 and names each
library compiled again, with the features of both builds; 0 with a count otherwise. A library
compiled again usually means that a test dependency turns on a feature that the build does not:
add it to the feature alignment block of crates/pkm-cli/Cargo.toml.
"""

import json
import os
import sys


def uplifted(path):
    """A unit's file as cargo names it once copied up from `deps/` (what a root unit reports)."""
    head, name = os.path.split(path)
    return os.path.join(os.path.dirname(head), name) if os.path.basename(head) == "deps" else path


def artifacts(path):
    """Every compiler artifact of a cargo JSON stream: (package id, target name, kinds,
    features, output files, fresh)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                m = json.loads(line)
            except json.JSONDecodeError:
                continue
            if m.get("reason") != "compiler-artifact":
                continue
            t = m["target"]
            out.append((m["package_id"], t["name"], "/".join(t["kind"]), tuple(m.get("features", [])),
                        tuple(sorted(uplifted(f) for f in m.get("filenames", []))),
                        bool(m.get("fresh"))))
    return out


def main():
    if len(sys.argv) != 3:
        print("usage: build-reuse.py BUILD.json TEST.json", file=sys.stderr)
        return 2
    build, test = artifacts(sys.argv[1]), artifacts(sys.argv[2])
    if not build:
        print(f"error: {sys.argv[1]} holds no compiler artifact: run cargo with --message-format=json", file=sys.stderr)
        return 2
    # a unit of the build is reused when the test run reports the same output files, fresh;
    # cargo names each variant of a unit (other features, other dependencies) by its own hash,
    # and copies a root unit's files up from deps/ (compared as copied up for that reason)
    in_test = {files: fresh for *_, files, fresh in test}
    again = []
    for pkg, name, kind, features, files, _ in build:
        if "bin" in kind.split("/") and files not in in_test:
            continue  # a binary no test needs
        fresh = in_test.get(files)
        if not fresh:
            variants = [f for p, n, k, f, _, _ in test if (p, n, k) == (pkg, name, kind)]
            why = "rebuilt" if fresh is False else (
                "compiled as another variant, features " + "; ".join("[" + ", ".join(v) + "]" for v in variants)
                if variants else "not used")
            if why == "not used":
                continue
            again.append(f"{pkg.split('#')[-1]} ({kind} {name}, features [{', '.join(features)}]): {why}")
    if again:
        print(f"error: the test run compiled {len(again)} of the build's units again:", file=sys.stderr)
        for a in again:
            print(f"  {a}", file=sys.stderr)
        return 1
    used = sum(1 for *_, files, _ in build if files in in_test)
    print(f"the test run reused the build: {used} of its {len(build)} units, all fresh; "
          f"{sum(1 for a in test if not a[5])} units compiled for the tests alone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
