"""The layout's rules that code review would otherwise have to remember."""

import subprocess
import sys

from singulate.compose import REPO_ROOT


def test_the_in_process_pipeline_imports_no_zenoh_adapter():
    probe = ("import sys, singulate.inprocess; "
             "print(sorted(m for m in sys.modules if m.startswith('services.') and m.endswith('.service')))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
