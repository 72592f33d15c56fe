"""scripts/code-shape.py counts every function (class bodies, constructors with initializer lists,
lambdas at namespace level), ignores braces in strings and comments, and fails over its limits;
the tree itself is within them (scripts/test.sh runs the check too)."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "code-shape.py"


def check(tmp_path, code, *args):
    d = tmp_path / "src"
    d.mkdir(exist_ok=True)
    (d / "a.cc").write_text(code)
    return subprocess.run([sys.executable, str(SCRIPT), str(d), "--top", "10", *args],
                          capture_output=True, text=True)


def body(n):
    return "".join(f"    x += {i};\n" for i in range(n))


def test_a_constructor_in_a_class_body_with_an_initializer_list_is_counted(tmp_path):
    code = ("namespace n {\nclass A {\n public:\n  A(int v)\n      : a_(v), b_{v + 1} {\n    int x = 0;\n"
            + body(70) + "  }\n\n private:\n  int a_, b_;\n};\n}  // namespace n\n")
    r = check(tmp_path, code)
    assert r.returncode == 1, r.stdout
    assert "a.cc:4: A has 74 lines (over 60)" in r.stdout


def test_inline_members_lambdas_and_free_functions_each_count(tmp_path):
    code = ("struct S {\n  int f() const {\n    int x = 0;\n" + body(5) + "    return x;\n  }\n};\n"
            "const auto g = [](int y) {\n  int x = y;\n" + body(3) + "  return x;\n};\n"
            "int h() {\n  int x = 0;\n" + body(2) + "  return x;\n}\n")
    r = check(tmp_path, code)
    assert r.returncode == 0, r.stdout
    assert "   9  " in r.stdout and "a.cc:2: f" in r.stdout
    assert "a.cc:12: lambda" in r.stdout
    assert "a.cc:19: h" in r.stdout


def test_braces_in_strings_comments_and_raw_strings_do_not_count(tmp_path):
    code = ('int f() {\n  const char* s = "{{{";  // }}}\n  /* { */\n  auto r = R"x(}})x";\n'
            "  char c = '{';\n  return 0;\n}\nint g() {\n  return 1;\n}\n")
    r = check(tmp_path, code)
    assert r.returncode == 0, r.stdout
    assert "a.cc:1: f" in r.stdout and "a.cc:8: g" in r.stdout


def test_a_long_file_fails(tmp_path):
    r = check(tmp_path, "int x;\n" * 601)
    assert r.returncode == 1 and "601 lines (over 600)" in r.stdout


def test_the_tree_is_within_the_limits():
    r = subprocess.run([sys.executable, str(SCRIPT)], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout
