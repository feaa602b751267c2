"""Only the referee and the labeller may read ground truth: perception, the rankers and the
planner work from sensing alone. A static check of their code for any ground-truth name."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SENSING_ONLY = ("services/perception", "services/ranker", "services/planner")
GROUND_TRUTH_NAMES = re.compile(r"ground_?truth|GROUND_TRUTH|groundtruth", re.IGNORECASE)


def test_sensing_services_never_name_a_ground_truth_key_or_message():
    offending = []
    for folder in SENSING_ONLY:
        files = sorted((ROOT / folder).rglob("*.py"))
        assert files, f"{folder} has no code"
        for path in files:
            for number, line in enumerate(path.read_text().splitlines(), 1):
                if GROUND_TRUTH_NAMES.search(line):
                    offending.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not offending, "ground truth named outside the referee and the labeller:\n" + "\n".join(offending)


def test_the_check_would_see_a_ground_truth_key():
    assert GROUND_TRUTH_NAMES.search("keys.ground_truth_frame") and GROUND_TRUTH_NAMES.search("NS/groundtruth/query")


def test_no_service_imports_the_privileged_tools():
    offending = [f"{path.relative_to(ROOT)}:{number}" for path in sorted((ROOT / "services").rglob("*.py"))
                 for number, line in enumerate(path.read_text().splitlines(), 1)
                 if re.match(r"\s*(from|import)\s+privileged\b", line)]
    assert not offending, "services/ must not import privileged/ (it reads ground truth): " + ", ".join(offending)
