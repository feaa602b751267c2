"""The layout's rules that code review would otherwise have to remember."""

import ast
import subprocess
import sys

from singulate.compose import REPO_ROOT


def test_the_in_process_pipeline_imports_no_zenoh_adapter():
    probe = ("import sys, singulate.inprocess; "
             "print(sorted(m for m in sys.modules if m.startswith('services.') and m.endswith('.service')))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_no_function_is_over_60_lines():
    long = []
    packages = ("services", "shared", "singulate", "privileged", "benchmarks")
    for path in sorted(p for name in packages for p in (REPO_ROOT / name).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 60:
                long.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno} {node.name}")
    assert not long, long
