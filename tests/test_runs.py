"""Run directories: records are never lost, an interrupted run resumes, the report's figures."""

import json
from types import SimpleNamespace

import pytest

from shared.messages import TRIAL_RECORD
from shared.session import SessionConfig
from singulate import bench, runs


def _record(trial_id, success=True, pushes=3, termination="success", after=(False, False, True)):
    return {"format": "singulate/trial_record", "trial_id": trial_id, "scene": trial_id, "experiment": "exp1",
            "method": "m", "n_objects": 4,
            "budget": 6, "success": success, "pushes": pushes, "termination": termination,
            "success_after_push": list(after), "initial_success": False, "time": {"total": 1.0}}


def test_results_survive_a_line_cut_short_by_a_crash(tmp_path):
    log = runs.ResultsLog(tmp_path / "results.jsonl")
    log.append(_record("exp1/000"))
    with open(log.path, "a") as fh:
        fh.write('{"trial_id": "exp1/001", "succ')        # the process died mid-write
    log.append(_record("exp1/002"))
    assert [r["trial_id"] for r in log.records()] == ["exp1/000", "exp1/002"]
    log.append(_record("exp1/003", termination="aborted", success=False))
    assert sorted(runs.finished_trials(tmp_path)) == ["exp1/000", "exp1/002"]


class _Session:
    def declare_subscriber(self, key, handler, **_):
        return type("Sub", (), {"undeclare": lambda self: None})()


class _AlwaysUp:
    def wait_up(self, *_, **__):
        return True

    def lost_since(self, *_):
        return None

    def close(self):
        pass


def test_an_interrupted_run_resumes_and_skips_finished_trials(tmp_path, monkeypatch):
    scenes = bench.experiment_scenes(1, 4)
    ran = []

    def fake_trial(session, keys, options, scene, step, watch):
        ran.append(scene["name"])
        if scene["name"] == "exp1/002" and len(ran) == 3:
            raise KeyboardInterrupt  # the run is stopped during its third trial
        return _record(scene["name"])

    monkeypatch.setattr(bench, "_trial", fake_trial)
    options = bench.BenchOptions(experiment=1, scenes=scenes, ranker="m", out=tmp_path)
    with pytest.raises(KeyboardInterrupt):
        bench.run_trials(_Session(), SessionConfig(), options, tmp_path, watch=_AlwaysUp())
    assert sorted(runs.finished_trials(tmp_path)) == ["exp1/000", "exp1/001"]
    records = bench.run_trials(_Session(), SessionConfig(), options, tmp_path, watch=_AlwaysUp())
    assert ran == ["exp1/000", "exp1/001", "exp1/002", "exp1/002", "exp1/003"]
    assert sorted(r["trial_id"] for r in records) == ["exp1/000", "exp1/001", "exp1/002", "exp1/003"]


def test_an_aborted_trial_runs_again_and_each_attempt_is_kept(tmp_path, monkeypatch):
    attempts = []

    def flaky(session, keys, options, scene, step, watch):
        attempts.append(step)
        return _record(scene["name"], termination="aborted", success=False) if len(attempts) == 1 \
            else _record(scene["name"])

    monkeypatch.setattr(bench, "_trial", flaky)
    options = bench.BenchOptions(experiment=1, scenes=bench.experiment_scenes(1, 1), ranker="m", out=tmp_path)
    records = bench.run_trials(_Session(), SessionConfig(), options, tmp_path, watch=_AlwaysUp())
    assert len(attempts) == 2 and records[0]["attempt"] == 2 and records[0]["termination"] == "success"
    assert len(runs.ResultsLog(tmp_path / runs.ABORTED).records()) == 1


def test_manifest_records_the_run_and_refuses_another_method(tmp_path):
    config = {"experiment": 1, "ranker": "baseline", "weights": None, "referee_stop": True}
    manifest = runs.write_manifest(tmp_path, config)
    assert manifest["config"] == config and "numpy" in manifest["packages"] and manifest["commit"]
    assert len(runs.write_manifest(tmp_path, config)["sessions"]) == 2
    with pytest.raises(ValueError, match="ranker='baseline'"):
        runs.write_manifest(tmp_path, config | {"ranker": "random"})
    runs.set_manifest_ranker(tmp_path, {"implementation": "baseline", "weights_sha256": None})
    assert json.loads((tmp_path / "manifest.json").read_text())["ranker"]["implementation"] == "baseline"


def test_wilson_interval_and_the_table_row():
    lo, hi = runs.wilson(14, 25)   # the paper's baseline, 14/25
    assert lo == pytest.approx(0.3707, abs=1e-4) and hi == pytest.approx(0.7333, abs=1e-4)
    records = [_record("a", pushes=2, after=(False, True)), _record("b", success=False, pushes=6,
                                                                 termination="budget", after=(False,) * 6)]
    table = runs.table_markdown([("baseline", records)])
    assert "| exp1 | 4 | baseline | 1/2 | 50 % (9-91 %) | 4.00 ± 2.83 | budget 1, success 1 | - | 0/2 |" in table
    assert runs.success_curve(records, 6) == [0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5]


def test_report_of_several_runs_draws_one_plot(tmp_path):
    for name, ok in (("baseline", True), ("random", False)):
        log = runs.ResultsLog(tmp_path / name / "results.jsonl")
        log.append(_record("exp1/000", success=ok) | {"method": name})
    table, (figure,) = runs.write_report([tmp_path / "baseline", tmp_path / "random"], tmp_path / "report")
    assert "baseline" in table.read_text() and "random" in table.read_text()
    assert figure.name == "success_vs_pushes.png" and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_of_several_experiments_has_one_table_and_a_plot_each(tmp_path):
    for name, experiment in (("b2", "exp2"), ("b1", "exp1"), ("r1", "exp1")):
        log = runs.ResultsLog(tmp_path / name / "results.jsonl")
        log.append(_record(f"{experiment}/000", success=True) | {"method": name, "experiment": experiment})
    table, figures = runs.write_report([tmp_path / n for n in ("b2", "b1", "r1")], tmp_path / "report")
    rows = [line for line in table.read_text().splitlines() if line.startswith("| exp")]
    assert [row.split(" | ")[2] for row in rows] == ["b1", "r1", "b2"]
    assert [f.name for f in figures] == ["success_vs_pushes_exp1.png", "success_vs_pushes_exp2.png"]


def test_report_refuses_what_is_not_a_run_directory(tmp_path, capsys):
    from singulate.cli import main

    runs.ResultsLog(tmp_path / "run" / "results.jsonl").append(_record("exp1/000"))
    (tmp_path / "run.log").write_text("a bench log\n")
    with pytest.raises(ValueError, match="run.log"):
        runs.write_report([tmp_path / "run", tmp_path / "run.log"], tmp_path / "report")
    assert main(["report", str(tmp_path / "run"), str(tmp_path / "run.log"), "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r" / "table.md").exists()


def test_a_run_directory_refuses_another_seed(tmp_path):
    config = {"experiment": 1, "ranker": "baseline", "weights": None, "referee_stop": True, "seed": 1}
    runs.write_manifest(tmp_path, config)
    with pytest.raises(ValueError, match="seed=1"):
        runs.write_manifest(tmp_path, config | {"seed": 2})


def test_the_seeds_summary_gives_each_rate_their_spread_and_the_pooled_interval():
    by_seed = {0: [_record("a"), _record("b", success=False, termination="budget")],
               1: [_record("a"), _record("b")], 2: [_record("a", success=False, termination="budget"),
                                                    _record("b", success=False, termination="budget")]}
    result = runs.seeds_summary(by_seed)
    assert [s["rate"] for s in result["seeds"].values()] == [0.5, 1.0, 0.0]
    assert result["rate_mean"] == pytest.approx(0.5) and result["rate_std"] == pytest.approx(0.5)
    assert result["pooled"]["success"] == 3 and result["pooled"]["trials"] == 6
    assert result["pooled"]["wilson"] == pytest.approx(runs.wilson(3, 6))
    text = runs.seeds_markdown("baseline", "exp1", result)
    assert "| 1 | 2/2 | 100 % |" in text and "pooled 3/6" in text


def test_the_final_record_of_a_rerun_trial_lists_every_aborted_attempt_in_order(tmp_path, monkeypatch):
    handlers = {}

    class Session(_Session):
        def declare_subscriber(self, key, handler, **_):
            handlers[key] = handler
            return super().declare_subscriber(key, handler)

    attempt_key = SessionConfig().keys.attempt
    lost = {"attempt": 1, "termination": "aborted", "reason": "planner lost", "missing": "planner", "lost_at": 12.5}
    answers = [_record("exp1/000", termination="aborted", success=False) | {"reason": "ranker refused"},
               _record("exp1/000") | {"reruns": [lost]}]   # the orchestrator reran one attempt itself

    def trial(session, keys, options, scene, step, watch):
        answer = answers.pop(0)
        if answer.get("reruns"):   # ... and published it, numbered within its request
            published = TRIAL_RECORD.encode(_record("exp1/000", termination="aborted", success=False) | lost)
            handlers[attempt_key](SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: published)))
        return answer

    monkeypatch.setattr(bench, "_trial", trial)
    options = bench.BenchOptions(experiment=1, scenes=bench.experiment_scenes(1, 1), ranker="m", out=tmp_path)
    (final,) = bench.run_trials(Session(), SessionConfig(), options, tmp_path, watch=_AlwaysUp())
    assert final["termination"] == "success" and final["attempt"] == 3
    first = {"attempt": 1, "termination": "aborted", "reason": "ranker refused"}
    assert final["reruns"] == [first, lost | {"attempt": 2}]
    aborted = runs.ResultsLog(tmp_path / runs.ABORTED).records()
    assert [(a["attempt"], a["reason"]) for a in aborted] == [(1, "ranker refused"), (2, "planner lost")]
    assert runs.ResultsLog(tmp_path / runs.RESULTS).records() == [final]


def test_an_aborted_trial_is_a_failure_and_the_table_gives_rank_and_falls(tmp_path):
    pushed = [{"push": 1, "plan_attempts": 1, "off_table": []}, {"push": 2, "plan_attempts": 4, "off_table": ["cup"]}]
    log = runs.ResultsLog(tmp_path / "results.jsonl")
    log.append(_record("exp1/000") | {"after_push": pushed})
    log.append(_record("exp1/001", termination="aborted", success=False, pushes=1)
               | {"after_push": [{"push": 1, "plan_attempts": 2, "off_table": []}]})
    log.append(_record("exp1/002", termination="aborted", success=False))
    log.append(_record("exp1/002"))                       # its rerun finished
    final = runs.final_records(tmp_path)
    assert sorted((r["trial_id"], r["termination"]) for r in final) == [
        ("exp1/000", "success"), ("exp1/001", "aborted"), ("exp1/002", "success")]
    s = runs.summary(final)
    assert (s["trials"], s["success"], s["executed_rank_median"], s["off_table_trials"]) == (3, 2, 2.0, 1)
    assert "| 2/3 | 67 % (21-94 %) | 2.33 ± 1.15 | aborted 1, success 2 | 2 | 1/3 |" in runs.table_markdown(
        [("m", final)])


def test_the_table_gives_success_by_executed_push_length(tmp_path):
    def push(length, success=False, executed=True):
        return {"push": 1, "length": length, "success": success, "executed": executed, "off_table": []}

    records = [_record("exp1/000") | {"after_push": [push(0.2), push(0.05), push(0.05, success=True)]},
               _record("exp1/001", success=False, termination="budget")
               | {"after_push": [push(0.2), push(0.1, executed=False)]}]
    rows = runs.length_rows(records)
    assert list(rows) == [0.2, 0.05]
    assert rows[0.2] == {"pushes": 2, "singulating": 0, "trials": 2, "trials_success": 1}
    assert rows[0.05] == {"pushes": 2, "singulating": 1, "trials": 1, "trials_success": 1}
    text = runs.lengths_markdown([("cnn", records)])
    assert "| exp1 | cnn | 20 cm | 2 (50 %) | 0 | 2 | 1/2 |" in text
    assert "| exp1 | cnn | 5 cm | 2 (50 %) | 1 | 1 | 1/1 |" in text
    log = runs.ResultsLog(tmp_path / "r" / "results.jsonl")
    for r in records:
        log.append(r)
    table, _ = runs.write_report([tmp_path / "r"], tmp_path / "r")
    assert "By executed push length" in table.read_text() and "| 5 cm |" in table.read_text()


def _run(tmp_path, name, outcomes, seed=0, lengths=None, scenes=None):
    run_dir = tmp_path / name
    runs.write_manifest(run_dir, {"experiment": 1, "set": "exp1", "seed": seed, "ranker": "baseline", "weights": None,
                                  "referee_stop": True, "lengths": lengths,
                                  "scenes": scenes or [f"scenes/exp1/{i:03d}.json" for i in range(len(outcomes))]})
    log = runs.ResultsLog(run_dir / "results.jsonl")
    for i, ok in enumerate(outcomes):
        log.append(_record(f"exp1/{i:03d}", success=ok, termination="success" if ok else "budget")
                   | {"method": "baseline"})
    return run_dir


def test_summaries_pool_a_rows_seeds_and_say_when_a_run_is_short(tmp_path, capsys):
    from singulate import summaries

    a = summaries.summarize(_run(tmp_path, "a", [True, False, True]), row="baseline", order=1)
    b = summaries.summarize(_run(tmp_path, "b", [True, True], seed=1, scenes=[f"s{i}" for i in range(3)]),
                            row="baseline", order=1)
    c = summaries.summarize(_run(tmp_path, "c", [False, False, False], lengths=[0.2]), order=0)
    assert (a["success"], a["trials"], a["expected"], a["lengths"], b["seed"]) == (2, 3, 3, None, 1)
    assert c["row"] == "baseline, lengths 20 cm" and summaries.file_name(c) == "exp1-baseline-s0-l20.json"
    table = summaries.results_table([a, b, c])
    rows = table.splitlines()
    assert rows[2].startswith("| the paper") and rows[3].startswith("| baseline, lengths 20 cm | 0/3 = 0 %")
    assert rows[4] == "| baseline | 4/5 = 80 % (38-96; seeds 0,1), 5 of 6 trials | - | - | - |"
    assert summaries.compare(a, c) == ["exp1/000: success after 3 -> budget after 3",
                                       "exp1/002: success after 3 -> budget after 3"]
    from singulate.cli import main
    folder = tmp_path / "summaries"
    assert main(["summarize", str(tmp_path / "a"), str(tmp_path / "c"), "--out", str(folder)]) == 0
    assert len(summaries.load_summaries(folder)) == 2
    assert main(["report", "--table", str(folder)]) == 0
    assert main(["report", str(tmp_path / "a")]) == 2   # run directories need --out
    first, second = sorted(folder.glob("*.json"))
    capsys.readouterr()
    assert main(["report", "--changed", str(second), str(first)]) == 0
    said = capsys.readouterr().out
    assert "exp1/000: success after 3 -> budget after 3" in said and "2 trials changed outcome, of 3" in said
    assert main(["report", "--changed", str(tmp_path / "a" / "results.jsonl"), str(first)]) == 2


def test_a_run_directory_refuses_other_push_lengths(tmp_path):
    _run(tmp_path, "r", [True], lengths=[0.2])
    with pytest.raises(ValueError, match="lengths"):
        runs.write_manifest(tmp_path / "r", {"experiment": 1, "ranker": "baseline", "weights": None,
                                             "referee_stop": True, "seed": 0, "lengths": None})


def test_an_incomplete_run_says_so_and_runs_of_one_method_make_one_row(tmp_path):
    _run(tmp_path, "part", [True], scenes=[f"s{i}" for i in range(25)])
    table, _ = runs.write_report([tmp_path / "part"], tmp_path / "one")
    assert "| 1/1 (1 of 25 trials: incomplete) |" in table.read_text()
    _run(tmp_path, "a", [True, False])
    _run(tmp_path, "b", [True, True], seed=1)
    table, (figure,) = runs.write_report([tmp_path / "a", tmp_path / "b"], tmp_path / "two")
    rows = [line for line in table.read_text().splitlines() if line.startswith("| exp1 | 4 |")]
    assert len(rows) == 1 and "| 3/4 |" in rows[0]
    assert figure.read_bytes()[:4] == b"\x89PNG"


def test_the_robots_own_stop_counts_giving_up_early_and_stopping_late(tmp_path):
    """--no-referee-stop: a trial that stops unsingulated gave up; one singulated after push k
    stopped in time when it ended for want of a positive proposal by push k + 1, and ended in time
    when anything (the budget too) ended it by then."""
    robot = {"stopping_rule": "robot"}
    records = [
        _record("a", success=True, pushes=3, termination="no_positive_proposal", after=(False, True, True)) | robot,
        _record("b", success=True, pushes=4, termination="no_positive_proposal",
                after=(True, True, True, True)) | robot,                           # 3 pushes too many
        _record("c", success=False, pushes=1, termination="no_positive_proposal", after=(False,)) | robot,
        _record("d", success=True, pushes=6, termination="budget", after=(False,) * 5 + (True,)) | robot,
        _record("e", success=False, pushes=2, termination="no_plan", after=(False, False)) | robot,
    ]
    stops = runs.stop_behaviour(records)
    assert (stops["trials"], stops["gave_up"], stops["reached"], stops["stopped_within_one"]) == (5, 1, 3, 1)
    assert stops["ended_within_one"] == 2                         # d: singulated by the budget's last push
    assert runs.stop_behaviour([_record("x")]) is None            # the referee stopped these
    log = runs.ResultsLog(tmp_path / "results.jsonl")
    for r in records:
        log.append(r)
    table, _ = runs.write_report([tmp_path], tmp_path / "report")
    assert "| m | 5 | 1/5 | 1/3 | 2/3 |" in table.read_text()


def test_failures_are_broken_down_by_the_families_left_closest():
    assert [runs.object_family(n) for n in ("convex_val_rock_3", "convex_box_0", "soup_can_5", "val_frustum_1")] == [
        "rock", "box", "soup_can", "val_frustum"]
    poses = {"convex_val_rock_0": {}, "convex_val_rock_1": {}, "convex_val_barrel_2": {}}
    records = [_record("a", success=False, termination="budget") | {"final_poses": poses,
                                                                    "after_push": [{"closest": ["convex_val_rock_0",
                                                                                                "convex_val_rock_1"]}]},
               _record("b") | {"final_poses": poses, "after_push": [{"closest": ["convex_val_rock_0",
                                                                                  "convex_val_barrel_2"]}]}]
    assert runs.failures_by_family(records) == {"barrel": {"trials": 2, "failed_closest": 0},
                                                "rock": {"trials": 2, "failed_closest": 1}}
    assert "| m | barrel 0/2, rock 1/2 |" in runs.families_markdown([("m", records)])
