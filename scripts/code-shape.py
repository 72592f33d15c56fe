#!/usr/bin/env python3
"""Lists C++ functions over --max-function lines and files over --max-file lines (default 60 and
600) under the given folders (default server/ plugins/ clients/). Every function counts: at
namespace level, in class bodies (constructors with initializer lists, inline members), and
lambdas bound at namespace or class level; a lambda inside a function counts as part of it. A
multi-line signature counts from its first line. Exit 1 when anything is over."""
import argparse
import pathlib
import re
import sys

CONTROL = re.compile(r"\b(if|for|while|switch|catch|do|else|try|return|case)\b")
SCOPE = re.compile(r"\b(namespace|class|struct|union|enum)\b|extern\s*\"\"")


def strip(text: str) -> str:
    """The code with comments, string and character literals and preprocessor lines blanked
    (newlines kept, so line numbers hold)."""
    out, i, n = [], 0, len(text)
    line_start = True
    while i < n:
        c = text[i]
        if line_start and c == "#":
            j = i
            while j < n and (text[j] != "\n" or text[j - 1] == "\\"):
                j += 1
            out.append("".join("\n" if ch == "\n" else " " for ch in text[i:j]))
            i = j
            continue
        if c == "\n":
            line_start = True
            out.append(c)
            i += 1
            continue
        if not c.isspace():
            line_start = False
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("".join("\n" if ch == "\n" else " " for ch in text[i:j]))
            i = j
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not text[i - 1].isalnum()):
            k = text.find("(", i + 2)
            delim = ")" + text[i + 2:k] + '"'
            j = text.find(delim, k)
            j = n if j < 0 else j + len(delim)
            out.append('""' + "".join("\n" if ch == "\n" else " " for ch in text[i + 2:j]))
            i = j
        elif c == '"' or (c == "'" and not (i > 0 and text[i - 1].isalnum())):
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            out.append(c + " " * (j - i - 1) + c)
            i = j + 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def functions(text: str):
    """(name, first line, line count) of every function body outside other functions."""
    code = strip(text)
    out = []
    stack = []  # kinds of the open blocks: "scope", "func", "other"
    header_start = 0  # where the current declaration's text begins
    init_depth = 0  # open braces of a brace-initializer inside a constructor's header
    line = 1
    starts = []  # (name, line) of open function blocks
    i = 0
    while i < len(code):
        c = code[i]
        if c == "\n":
            line += 1
        if init_depth:
            init_depth += (c == "{") - (c == "}")
            i += 1
            continue
        in_func = "func" in stack
        if c == ";" and not in_func:
            header_start = i + 1
        elif c == "{":
            header = code[header_start:i]
            access = re.match(r"\s*((public|private|protected)\s*:(?!:)\s*)+", header)
            if access:  # an access label is not part of the declaration after it
                header = header[access.end():]
            if in_func:
                stack.append("other")
            else:
                prev = header.rstrip()[-1:] if header.strip() else ""
                if re.search(r"\)\s*:(?!:)", header) and (prev.isalnum() or prev in "_>"):
                    init_depth = 1  # a member's brace initializer: part of the header
                    i += 1
                    continue
                if "(" in header and not CONTROL.match(header.strip()) and not header.rstrip().endswith("=") \
                        and not SCOPE.search(header.split("(")[0]):
                    name = re.findall(r"([\w:~]+|operator\W+)\s*\(", header)
                    first = line - header.lstrip().count("\n")
                    stack.append("func")
                    starts.append((name[0] if name else "lambda", first))
                elif SCOPE.search(header) or not header.strip():
                    stack.append("scope" if SCOPE.search(header) else "other")
                else:
                    stack.append("other")
            header_start = i + 1
        elif c == "}":
            kind = stack.pop() if stack else "other"
            if kind == "func" and "func" not in stack:
                name, first = starts.pop()
                out.append((name, first, line - first + 1))
            elif kind == "func":
                starts.pop()
            if "func" not in stack:
                header_start = i + 1
        i += 1
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*", default=["server", "plugins", "clients"])
    ap.add_argument("--max-function", type=int, default=60)
    ap.add_argument("--max-file", type=int, default=600)
    ap.add_argument("--top", type=int, default=0, help="also print the N longest functions and files")
    a = ap.parse_args()
    bad, funcs, files = 0, [], []
    for d in a.dirs:
        for p in sorted(pathlib.Path(d).rglob("*")):
            if p.suffix not in (".cc", ".h", ".hpp", ".cpp") or "build" in p.parts:
                continue
            text = p.read_text()
            n = len(text.splitlines())
            files.append((n, str(p)))
            if n > a.max_file:
                print(f"{p}: {n} lines (over {a.max_file})")
                bad += 1
            for name, line, count in functions(text):
                funcs.append((count, f"{p}:{line}: {name}"))
                if count > a.max_function:
                    print(f"{p}:{line}: {name} has {count} lines (over {a.max_function})")
                    bad += 1
    if a.top:
        print("longest functions:")
        for count, where in sorted(funcs, reverse=True)[:a.top]:
            print(f"  {count:4d}  {where}")
        print("longest files:")
        for count, where in sorted(files, reverse=True)[:a.top]:
            print(f"  {count:4d}  {where}")
    print(f"code-shape: {bad} over the limits")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
