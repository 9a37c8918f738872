#!/usr/bin/env python3
"""Fails when a source file or a function outgrows the house rules (docs/architecture.md).

Every `.rs` file of a crate's code (crates/*/src, the Python package's included): at most 700
lines. Every function there: at most 120 lines from its `fn` line to its closing brace, unless
its doc comment says why it must be one piece (the words "one piece"). Tests, benchmarks and
examples are left out: a test reads top to bottom as one case, and a test file grows with its
cases. Prints each offender and exits 1, or prints what it checked and exits 0.

    scripts/house-sizes.py [CRATES_DIR]
"""
import pathlib
import re
import sys

MAX_FILE = 700
MAX_FN = 120
root = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent / "crates"
fn_re = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?(?:extern\s+\"C\"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")


def strip(line):
    """The line without its string literals and `//` comment, for brace counting."""
    line = re.sub(r"'(?:\\.|[^'\\])'", "''", line)  # char literals such as '{'
    line = re.sub(r'"(?:\\.|[^"\\])*"', '""', line)
    i = line.find("//")
    return line[:i] if i >= 0 else line


bad = []
files = fns = 0
for f in sorted(root.glob("*/*/**/*.rs")):
    rel = f.relative_to(root)
    if rel.parts[1] != "src" or "target" in rel.parts:
        continue
    files += 1
    lines = f.read_text().splitlines()
    if len(lines) > MAX_FILE:
        bad.append(f"{rel}: {len(lines)} lines (at most {MAX_FILE})")
    for i, line in enumerate(lines):
        m = fn_re.match(line)
        if not m or line.lstrip().startswith("//"):
            continue
        # the body: from the first `{` after the signature to the brace that closes it
        depth, start, end = 0, None, None
        for j in range(i, len(lines)):
            s = strip(lines[j])
            if start is None and ";" in s and "{" not in s:
                break  # a declaration without a body (trait method, extern)
            for ch in s:
                if ch == "{":
                    if start is None:
                        start = j
                    depth += 1
                elif ch == "}":
                    depth -= 1
                    if start is not None and depth == 0:
                        end = j
                        break
            if end is not None:
                break
        if end is None:
            continue
        fns += 1
        n = end - i + 1
        if n > MAX_FN:
            k, doc = i - 1, []
            while k >= 0 and (lines[k].lstrip().startswith(("///", "#[", "//"))):
                doc.append(lines[k])
                k -= 1
            if not any("one piece" in d for d in doc):
                bad.append(f"{rel}:{i + 1}: fn {m.group(1)} is {n} lines (at most {MAX_FN}, or say in its doc why it is one piece)")
for b in bad:
    print(b)
if bad:
    print(f"{len(bad)} files or functions over the house's sizes", file=sys.stderr)
    sys.exit(1)
print(f"house sizes: {files} files, {fns} functions, none over {MAX_FILE} / {MAX_FN} lines")
