"""Held-out validation figures of shared/push_cnn/validation.py on hand-made scores."""

import numpy as np

from shared.push_cnn.validation import dense_validation, expected_calibration_error, frame_top1, reliability


def test_top1_counts_only_frames_with_a_positive():
    scores = np.array([0.9, 0.1, 0.2, 0.8, 0.5, 0.4])
    labels = np.array([1, 0, 1, 0, 0, 0])
    frames = np.array(["a", "a", "b", "b", "c", "c"])
    assert frame_top1(scores, labels, frames) == (1, 2)   # a hit, b missed, c has no positive


def test_reliability_bins_and_calibration():
    scores = np.array([0.05, 0.05, 0.95, 0.95])
    labels = np.array([0.0, 0.0, 1.0, 0.0])
    bins = reliability(scores, labels)
    assert [b["n"] for b in bins] == [2, 0, 0, 0, 0, 0, 0, 0, 0, 2]
    assert bins[9]["observed_rate"] == 0.5 and bins[1]["mean_probability"] is None
    assert expected_calibration_error(bins) == round((2 * 0.05 + 2 * 0.45) / 4, 4)


def test_dense_validation_executed_ap_uses_executed_labels():
    scores = np.array([0.9, 0.2, 0.3, 0.7])
    labels = np.array([0.0, 1.0, 0.0, 1.0])             # counterfactual
    executed = np.array([True, False, True, False])
    executed_labels = np.array([1.0, 0.0, 0.0, 0.0])    # what the executed pushes really did
    result = dense_validation(scores, labels, np.array(["a", "a", "b", "b"]), executed, executed_labels)
    assert result["executed_average_precision"] == 1.0   # the executed positive scored highest of the two
    assert result["top1"] == 0.5 and result["positive_rate"] == 0.5
    assert result["average_precision"] == round((1 / 2 + 2 / 4) / 2, 4)


def test_top1_executable_takes_the_best_proposal_that_has_a_plan():
    from shared.push_cnn.validation import frame_top1_executable

    scores = np.array([0.9, 0.5, 0.1, 0.8, 0.3, 0.7, 0.2])
    labels = np.array([0, 1, 0, 1, 0, 0, 1])
    frames = np.array(["a", "a", "a", "b", "b", "c", "c"])
    planned = np.array([False, True, True, False, True, True, True])   # a: the top one has no plan
    asked = np.array([True] * 5 + [False] * 2)                          # c: no verdicts
    assert frame_top1_executable(scores, labels, frames, planned, asked) == (1, 2)   # a hit, b missed
    result = dense_validation(scores, labels.astype(float), frames, np.zeros(7, bool), np.zeros(7),
                              np.where(asked, np.where(planned, 0, 3), 255))
    assert result["top1_executable"] == 0.5 and result["frames_with_verdicts"] == 2


def test_by_frame_kind_separates_start_frames_from_frames_after_a_push():
    from shared.push_cnn.validation import by_frame_kind, kind_mean_average_precision

    scores = np.array([0.9, 0.1, 0.2, 0.8, 0.6, 0.4])
    labels = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    frames = np.array(["s#1", "s#1", "s#2", "s#2", "t#1", "t#1"])
    pushes = np.array([1, 1, 2, 2, 1, 1])
    kinds = by_frame_kind(scores, labels, frames, np.zeros(6, bool), np.zeros(6), None, pushes)
    start = kinds["start"]
    assert start["top1"] == 1.0 and start["frames"] == 2 and start["average_precision"] == 1.0
    assert kinds["after_a_push"]["top1"] == 0.0 and kinds["after_a_push"]["frames"] == 1
    assert kind_mean_average_precision(kinds) == round((1.0 + kinds["after_a_push"]["average_precision"]) / 2, 4)
    assert kind_mean_average_precision({"start": start}) is None   # one kind only: no such figure


def test_stop_threshold_lets_at_most_the_limit_of_frames_with_a_positive_stop():
    from shared.push_cnn.validation import frame_best, stop_figures, stop_threshold

    # frames 0..19 each hold a positive; frame k's best score is k / 100; frame "n" has no positive
    scores = np.array([k / 100 for k in range(20)] + [0.01, 0.5])
    labels = np.array([1.0] * 20 + [0.0, 0.0])
    frames = np.array([f"f{k:02d}" for k in range(20)] + ["n", "n"])
    best, has_positive = frame_best(scores, labels, frames)
    assert has_positive.sum() == 20 and best[-1] == 0.5
    assert stop_threshold(best, has_positive, 0.1) == 0.02   # 2 of 20 frames (10 %) stop below 0.02
    assert stop_figures(best, has_positive, 0.02)["false_stop_rate"] == 0.1
    assert stop_figures(best, has_positive, 0.021)["false_stop_rate"] == 0.15   # any higher: more than the limit
    assert stop_figures(best, has_positive, 0.6)["stop_rate_without_positive"] == 1.0
    assert stop_threshold(best, np.zeros_like(has_positive)) is None


def test_stop_validation_takes_the_lower_threshold_of_the_two_kinds_of_frame():
    from shared.push_cnn.validation import stop_validation

    scores = np.array([0.30, 0.40, 0.05, 0.20])
    labels = np.array([1.0, 1.0, 1.0, 1.0])
    frames = np.array(["s#1", "t#1", "s#2", "t#2"])
    pushes = np.array([1, 1, 2, 2])
    stop = stop_validation(scores, labels, frames, pushes, current=0.1)
    assert stop["by_frame"]["start"]["threshold"] == 0.30 and stop["by_frame"]["after_a_push"]["threshold"] == 0.05
    assert stop["threshold"] == 0.05   # after a push the scores are lower: that kind decides
    assert stop["by_frame"]["after_a_push"]["at_current"]["false_stop_rate"] == 0.5
    assert stop["by_frame"]["start"]["at_threshold"]["false_stop_rate"] == 0.0


def test_the_written_stop_threshold_is_rounded_down_so_its_own_frame_does_not_stop():
    from shared.push_cnn.validation import stop_validation

    best = 0.0989158973   # the one frame's best score: rounded to 6 decimals it would be 0.098916
    stop = stop_validation(np.array([best, 0.01]), np.array([1.0, 0.0]), np.array(["s#1", "s#1"]), np.array([1, 1]))
    assert stop["threshold"] == 0.098915 and stop["by_frame"]["start"]["at_threshold"]["false_stop_rate"] == 0.0


def test_a_written_stop_threshold_is_the_cnn_rankers_decision_threshold(tmp_path):
    import shutil

    from shared.push_cnn.network import WEIGHTS_DIR, decision_threshold, load_network, read_manifest
    from shared.push_cnn.validation import stop_validation, write_stop_threshold

    for suffix in (".pt", ".json"):
        shutil.copy(WEIGHTS_DIR / f"dense-f1{suffix}", tmp_path / f"w{suffix}")
    weights = str(tmp_path / "w.pt")
    rate = read_manifest(tmp_path / "w.pt")["dataset"]["positive_rate"]
    assert decision_threshold(read_manifest(tmp_path / "w.pt")) == rate   # no stop yet: the positive rate
    # one frame, whose best score is 0.2: the robot stops below it
    stop = stop_validation(np.array([0.03, 0.2]), np.array([1.0, 0.0]), np.array(["a#1", "a#1"]), np.array([1, 1]))
    write_stop_threshold(weights, stop, "digest", [tmp_path / "data"])
    _, _, manifest = load_network(weights)   # the weights file is untouched: its sha256 still matches
    assert decision_threshold(manifest) == 0.2 and manifest["stop"]["dataset"] == "digest"


def test_policy_stops_counts_frames_where_the_collecting_policy_scored_nothing_positive(tmp_path):
    import json

    from shared.push_cnn.validation import policy_stops

    (tmp_path / "frames").mkdir()
    # scene 0, two frames: push 1 (3 proposals, one singulates, best score 0.4: a false stop) and
    # push 2 (2 proposals, none singulates, best 0.7: no stop)
    np.savez(tmp_path / "frames" / "00000.npz", proposal_offsets=np.array([0, 3, 5]),
             proposal_score=np.array([0.4, 0.1, 0.0, 0.7, 0.2], np.float32),
             proposal_label=np.array([0, 1, 0, 0, 0], np.uint8))
    lines = [{"scene_index": 0, "push": 2}, {"scene_index": 0, "push": 1}]
    (tmp_path / "interactions.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    (tmp_path / "collection.json").write_text(json.dumps({"policy": "cnn", "weights": "w", "positive_threshold": 1e-6}))
    stops = policy_stops(tmp_path)
    assert stops["positive_threshold"] == 1e-6
    assert stops["by_frame"]["start"] == {"frames_with_positive": 1, "false_stops": 1, "frames_without_positive": 0,
                                          "stops": 0, "false_stop_rate": 1.0, "positives": 1,
                                          "positives_scored_zero": 0, "false_stops_every_positive_zero": 0}
    assert stops["by_frame"]["after_a_push"]["frames_without_positive"] == 1
    assert stops["by_frame"]["after_a_push"]["stops"] == 0


def test_held_out_shapes_count_apart_in_the_stop_and_weigh_as_much_as_the_training_family():
    from shared.push_cnn.dense import family_of
    from shared.push_cnn.validation import selection_average_precision, stop_validation

    assert family_of("val-shapes-0/00003") == "val-shapes" and family_of("train-2/00003") == "train"
    assert family_of("convex-1/00003") == "convex" and family_of("convex-val-0/00003") == "convex-val"
    scores = np.array([0.30, 0.10])
    frames = np.array(["train-0/1#1", "val-shapes-0/1#1"])
    stop = stop_validation(scores, np.ones(2), frames, np.array([1, 1]), families=np.array(["train", "val-shapes"]))
    assert set(stop["by_frame"]) == {"start", "val-shapes start"}
    assert stop["threshold"] == 0.10   # the unseen shapes score lower: they decide
    by_family = {"train": {"kind_mean_average_precision": 0.5}, "val-shapes": {"kind_mean_average_precision": 0.3}}
    assert selection_average_precision(by_family) == 0.4
    assert selection_average_precision({"train": {"kind_mean_average_precision": None}}) is None


def test_regret_is_the_best_value_less_the_pick_among_planned_proposals_where_verdicts_are_asked():
    from shared.push_cnn.validation import frame_regrets, regret_figures

    # frame a (verdicts): the top score (0.9, value 1.0) has no plan, so the pick is row 1 (0.7 -> value 0.6)
    # frame b (no verdicts): the top score overall, row 3 (value 0.5); best 0.8: regret 0.3
    # frame c (old collection, no values): left out and counted
    scores = np.array([0.9, 0.7, 0.1, 0.8, 0.2, 0.5, 0.4])
    values = np.array([1.0, 0.6, 0.4, 0.5, 0.8, np.nan, np.nan])
    frames = np.array(["a", "a", "a", "b", "b", "c", "c"])
    verdicts = np.array([3, 0, 0, 255, 255, 255, 255])
    regrets = frame_regrets(scores, values, frames, verdicts == 0, verdicts != 255)
    assert np.allclose(regrets.regret, [0.4, 0.3]) and regrets.among_planned.tolist() == [True, False]
    figures = regret_figures(regrets)
    assert figures["mean_regret"] == 0.35 and figures["regret_frames"] == 2
    assert figures["mean_regret_planned"] == 0.4 and figures["regret_frames_planned"] == 1
    assert figures["mean_regret_without_verdicts"] == 0.3 and figures["regret_frames_without_verdicts"] == 1
    assert figures["regret_frames_without_values"] == 1 and figures["regret_frames_without_plan"] == 0


def test_regret_ties_go_to_the_lowest_proposal_index_and_frames_without_a_plan_are_counted_apart():
    from shared.push_cnn.validation import frame_regrets, regret_figures

    # frame a: rows 0 and 1 tie on score: row 0 (value 0.5) is picked, best 0.9: regret 0.4
    # frame b: rows 2 and 3 tie, row 2 is the best value: regret 0; frame c: asked, nothing has a plan
    scores = np.array([0.6, 0.6, 0.3, 0.3, 0.9, 0.1])
    values = np.array([0.5, 0.9, 1.0, 0.2, 0.7, 0.6])
    frames = np.array([7, 7, 8, 8, 9, 9])
    asked = np.array([False, False, False, False, True, True])
    regrets = frame_regrets(scores, values, frames, np.zeros(6, bool), asked)
    assert np.allclose(regrets.regret, [0.4, 0.0]) and regrets.without_plan == 1
    # rows reversed, no verdicts: each tie now goes to the other proposal (frames 7, 8, 9 in order):
    # 7 picks value 0.9 (its best), 8 picks 0.2 of a best 1.0, 9 picks its top score 0.9 (value 0.7, its best)
    reversed_rows = frame_regrets(scores[::-1], values[::-1], frames[::-1])
    assert np.allclose(reversed_rows.regret, [0.0, 0.8, 0.0])
    assert regret_figures(frame_regrets(scores, np.full(6, np.nan), frames))["mean_regret"] is None


def test_dense_validation_reports_regret_beside_ap_and_top1():
    scores = np.array([0.9, 0.2, 0.3, 0.7])
    labels = np.array([0.0, 1.0, 0.0, 1.0])
    frames = np.array(["a", "a", "b", "b"])
    values = np.array([0.5, 1.0, 0.4, 0.8])   # a: picks 0.5 of a best 1.0; b: picks the best
    result = dense_validation(scores, labels, frames, np.zeros(4, bool), np.zeros(4), None, values)
    assert result["mean_regret"] == 0.25 and result["regret_frames"] == 2 and result["top1"] == 0.5
    assert result["mean_regret_planned"] is None and result["regret_frames_without_verdicts"] == 2
    old = dense_validation(scores, labels, frames, np.zeros(4, bool), np.zeros(4))   # no values at all
    assert old["mean_regret"] is None and old["regret_frames_without_values"] == 2
