"""The command line refuses bad input in one line, with exit 2, before anything starts."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest

from shared.push_cnn.network import WEIGHTS_DIR, WeightsError, load_network
from singulate.cli import main


def _refused(argv: list[str], capsys, needle: str) -> None:
    with pytest.raises(SystemExit) as stop:   # argparse's own refusals
        main(argv)
    assert stop.value.code == 2 and needle in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--experiment", "1", "--ranker", "nosuch"], "unknown ranker 'nosuch': choose one of"),
    (["trial", "--scene", "scenes/exp1/000.json", "--weights", "nosuch"], "unknown weights 'nosuch'"),
    (["bench", "--experiment", "1", "--ranker", "baseline", "--weights", "dense-f1"], "--weights is for --ranker cnn"),
    (["bench", "--experiment", "1", "--seed", "1", "--seeds", "0", "1"], "--seed and --seeds"),
    (["bench", "--experiment", "1", "--seed", "0", "--seeds", "1", "2"], "--seed and --seeds"),
    (["up", "--ranker", "nosuch"], "unknown ranker 'nosuch'"),
    (["up", "--ranker", "baseline", "--weights", "dense-f1"], "--weights is for --ranker cnn"),
    (["up", "--skip", "nosuch"], "--skip names no service"),
    (["up", "--scene", "no/such/scene.json"], "no/such/scene.json"),
    (["report", "--table", "no/such/folder"], "not a folder of run summaries"),
    (["bench", "--experiment", "1", "--lengths", "0.2", "0.2"], "lengths"),
    (["collect", "--policy", "random", "--interactions", "5", "--out", "x", "--lookahead"],
     "--lookahead needs --dense"),
])
def test_a_bad_name_or_flag_is_one_line_and_exit_2(argv, needle, caplog):
    assert main(argv) == 2
    assert needle in caplog.text and "Traceback" not in caplog.text


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--experiment", "1", "--trials", "0"], "0 is not a positive count"),
    (["bench", "--experiment", "1", "--trials", "-3"], "-3 is not a positive count"),
    (["collect", "--policy", "random", "--interactions", "0", "--out", "x"], "not a positive count"),
    (["collect", "--policy", "random", "--interactions", "3", "--out", "x", "--workers", "-1"], "not a positive"),
])
def test_counts_refuse_0_and_negatives(argv, needle, capsys):
    _refused(argv, capsys, needle)


def test_an_out_that_is_a_file_is_refused(tmp_path, caplog):
    target = tmp_path / "file"
    target.write_text("not a run")
    assert main(["trial", "--scene", "scenes/exp1/000.json", "--ranker", "baseline", "--out", str(target)]) == 2
    assert "is a file, not a run directory" in caplog.text


def test_an_up_whose_run_directory_is_a_file_is_refused(tmp_path, caplog):
    target = tmp_path / "file"
    target.write_text("not a run")
    assert main(["up", "--out", str(target)]) == 2 and "is a file, not a run directory" in caplog.text


@pytest.mark.parametrize("mutate, needle", [
    (lambda o: o[0]["pose"]["position"].__setitem__(2, o[0]["pose"]["position"][2] + 1.0), "nothing holds it up"),
    (lambda o: o[1].update(pose=json.loads(json.dumps(o[0]["pose"]))), "overlap by"),
    (lambda o: o[0]["pose"]["position"].__setitem__(0, 5.0), "off the table top"),
    (lambda o: o[1].pop("mass"), "objects[1] (jar_1).mass: missing"),
])
def test_scenes_validate_names_a_scene_that_cannot_be(tmp_path, capsys, mutate, needle):
    scene = json.loads(open("scenes/exp1/000.json").read())
    mutate(scene["objects"])
    (tmp_path / "bad.json").write_text(json.dumps(scene))
    assert main(["scenes", "validate", "scenes/exp1/000.json", str(tmp_path / "bad.json")]) == 1
    said = capsys.readouterr().out
    assert needle in said and "bad.json" in said and "1 valid, 1 invalid" in said


def test_every_option_of_every_command_says_what_it_does():
    import argparse

    from singulate.cli import build_parser

    def silent(parser, where):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield from silent(child, f"{where} {name}")
            elif not action.help and not isinstance(action, argparse._HelpAction):
                yield f"{where} {'/'.join(action.option_strings) or action.dest}"

    assert list(silent(build_parser(), "singulate")) == []


def test_scenes_generate_keeps_a_set_unless_forced(tmp_path, caplog):
    argv = ["scenes", "generate", "--set", "mine", "--count", "1", "--objects", "2", "--out", str(tmp_path)]
    assert main(argv) == 0
    before = (tmp_path / "mine" / "000.json").read_bytes()
    assert main(argv + ["--seed", "3"]) == 2 and "pass --force" in caplog.text
    assert (tmp_path / "mine" / "000.json").read_bytes() == before
    assert main(argv + ["--seed", "3", "--force"]) == 0 and (tmp_path / "mine" / "000.json").read_bytes() != before


def test_the_names_are_listed_and_the_version_said(capsys):
    assert main(["list", "rankers"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in ("cnn", "baseline", "random", "oracle", "oracle2"))
    assert main(["list", "weights"]) == 0 and capsys.readouterr().out.startswith("convex-g8-ownm")
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.startswith("singulate ")


def test_garbage_weights_beside_their_manifest_are_refused_in_one_line(tmp_path):
    weights = tmp_path / "junk.pt"
    weights.write_bytes(b"\x80\x04 not a checkpoint at all" * 10)
    manifest = json.loads((WEIGHTS_DIR / "dense-f1.json").read_text())
    manifest["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    weights.with_suffix(".json").write_text(json.dumps(manifest))
    with pytest.raises(WeightsError, match="not .*weights") as found:
        load_network(str(weights))
    assert "weights_only" not in str(found.value)
    assert main(["trial", "--scene", "scenes/exp1/000.json", "--weights", str(weights)]) == 2   # before any stack
    shutil.copy(WEIGHTS_DIR / "dense-f1.pt", tmp_path / "ok.pt")   # the same file under another name loads
    (tmp_path / "ok.json").write_text((WEIGHTS_DIR / "dense-f1.json").read_text())
    load_network(str(tmp_path / "ok.pt"))


def test_doctor_says_what_is_there_and_what_to_do_where_it_is_not(capsys, monkeypatch):
    from singulate import doctor

    assert main(["doctor"]) == 0
    said = capsys.readouterr().out
    assert said.count("ok ") == len(doctor.CHECKS) and "everything singulate needs is here" in said
    monkeypatch.setitem(doctor.PACKAGES, "no_such_module_here", "no-such-package")
    monkeypatch.setattr(doctor, "RENDER_PROBE", "raise SystemExit('failed to find a rendering device')")
    assert main(["doctor"]) == 1
    said = capsys.readouterr().out
    assert "FAIL packages: cannot import no-such-package" in said and "make setup" in said
    assert "FAIL rendering (Vulkan)" in said and "lavapipe" in said and "failed to find a rendering device" in said


def test_conformance_of_perception_says_the_stacks_errors_at_its_bad_frames_are_expected():
    from singulate.conformance import Check, report

    checks = [Check("a frame of another schema is refused", True)]
    assert "are expected" in report(checks, "perception") and "1/1 checks passed" in report(checks, "perception")
    assert "note:" not in report(checks, "ranker")
