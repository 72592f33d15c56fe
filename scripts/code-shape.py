#!/usr/bin/env python3
"""Lists C++ functions over --max-function lines and files over --max-file lines (default 60 and
500) under the given folders (default server/). A file whose first comment says why it is longer
("long file: <reason>") is let through. Exit 1 when anything is over."""
import argparse
import pathlib
import re
import sys


def functions(text: str):
    """(name, first line, line count) of every function body outside classes: a brace-balanced
    block at namespace level whose opening follows a parameter list. Namespace braces are
    ignored; a multi-line signature counts from its first line."""
    out = []
    depth, start, name, pending = 0, None, None, None
    call = re.compile(r"([\w:~]+)\s*\(")
    for i, line in enumerate(text.splitlines()):
        code = re.sub(r"//.*", "", line)
        code = re.sub(r'"(\\.|[^"\\])*"', '""', code)
        stripped = code.strip()
        if stripped.startswith("namespace") or re.match(r"^}\s*$", stripped) and "namespace" in line:
            continue
        if depth == 0 and start is None:
            if pending is None and call.search(code) and not stripped.startswith(("#", "return", "using", "typedef")):
                pending = (i, call.search(code).group(1))
            if pending is not None and "{" in code and ")" in "".join(text.splitlines()[pending[0]:i + 1]):
                start, name = pending
                pending = None
            elif pending is not None and (stripped.endswith(";") or stripped.endswith("}")):
                pending = None
        depth += code.count("{") - code.count("}")
        if start is not None and depth == 0:
            out.append((name, start + 1, i - start + 1))
            start = None
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*", default=["server"])
    ap.add_argument("--max-function", type=int, default=60)
    ap.add_argument("--max-file", type=int, default=500)
    a = ap.parse_args()
    bad = 0
    for d in a.dirs:
        for p in sorted(pathlib.Path(d).rglob("*")):
            if p.suffix not in (".cc", ".h"):
                continue
            text = p.read_text()
            n = len(text.splitlines())
            if n > a.max_file and "long file:" not in "\n".join(text.splitlines()[:5]):
                print(f"{p}: {n} lines (over {a.max_file})")
                bad += 1
            for name, line, count in functions(text):
                if count > a.max_function:
                    print(f"{p}:{line}: {name} has {count} lines (over {a.max_function})")
                    bad += 1
    print(f"code-shape: {bad} over the limits")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
