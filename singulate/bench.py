"""``singulate trial`` and ``singulate bench``: trials sent to the orchestrator service, records kept
in a run directory (results.jsonl, manifest.json, table.md, success_vs_pushes.png, recording.rrd)."""

from __future__ import annotations

import glob
import json
import logging
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import zenoh

from services.orchestrator.trial import TrialSpec, aborted_record
from shared.client import RequestError, request, settings_in_use
from shared.experiments import experiment
from shared.keys import Keys
from shared.liveliness import LOSS_GRACE_S, RERUNS, AliveWatch, implementations_alive
from shared.messages import PROGRESS, TRIAL_RECORD, TRIAL_REQUEST
from shared.protocol import STOP_RULE_ENV, new_run_id
from shared.scene import load_scene, perturb_scene
from shared.session import SessionConfig
from shared.wire import WireError
from singulate import runs
from singulate.client import connect
from singulate.compose import REPO_ROOT
from singulate.launcher import PRIVILEGED_RANKERS

log = logging.getLogger("singulate")

ROLES = ("simrobot", "perception", "ranker", "planner", "orchestrator")
TRIAL_TIMEOUT = 3600.0   # s: one trial, every push and every wait for a lost service included


@dataclass
class BenchOptions:
    experiment: int | None
    scenes: list[Path]
    ranker: str
    weights: str | None = None
    seed: int = 0             # the run's seed (docs/protocol.md, "Seeds"); not 0: perturbed starts
    set_name: str = ""        # the scene set's name in the records ("exp1", or a --scenes folder's)
    out: Path | None = None
    referee_stop: bool = True
    retries: int = 2          # an aborted trial runs again this many times
    record: bool = True       # recording.rrd in the run directory
    viewer: bool = False      # serve a web viewer on the private stack's recording
    lengths: tuple[float, ...] | None = None   # perception's push lengths (None: its own setting)
    stop_rule: str | None = None   # the orchestrator's stop rule (None: its own setting; shared/protocol.py)
    lanes: str | None = None       # "auto": spread the trials over every lane on the router (singulate/lanes.py)
    weights_given: bool = field(default=False, init=False)   # --weights was given (not the cnn's default)

    def __post_init__(self) -> None:
        self.weights_given = self.weights is not None
        if self.ranker == "cnn" and not self.weights:
            from shared.push_cnn.network import DEFAULT_WEIGHTS

            self.weights = DEFAULT_WEIGHTS
        if not self.set_name and self.experiment:
            self.set_name = experiment(self.experiment).name

    @property
    def method(self) -> str:
        """The record's method: the ranker, and a learned ranker's weights ("cnn-vanilla"); a
        privileged ranker says so ("oracle-privileged-ground-truth")."""
        if self.ranker in PRIVILEGED_RANKERS:
            return implementation_of(self.ranker)
        return f"{self.ranker}-{Path(self.weights).stem}" if self.weights else self.ranker


def experiment_scenes(number: int, trials: int | None = None) -> list[Path]:
    """The shipped scenes of an experiment of the registry (shared/experiments.py), the first ``trials``."""
    e = experiment(number)
    scenes = sorted((REPO_ROOT / "scenes" / e.name).glob("*.json"))
    if len(scenes) != e.scenes:
        raise ValueError(f"{e.name} has {len(scenes)} scenes under scenes/{e.name}/, not the {e.scenes} of its "
                         f"recipe (singulate scenes generate --experiment {number})")
    return scenes[:trials] if trials else scenes


def scene_set(where: str, trials: int | None = None) -> tuple[str, list[Path]]:
    """A set's name and its scene files: every *.json in a folder, or the files a glob matches
    (``"mine/*.json"``); the name is the folder's. Each file is checked before anything runs."""
    path = Path(where).expanduser()
    if path.is_dir():
        files, folder = sorted(path.glob("*.json")), path
    else:
        files = sorted(Path(p) for p in glob.glob(str(path), recursive=True) if p.endswith(".json"))
        folder = Path(glob.escape(str(path))).parent if not files else files[0].parent
    if not files:
        raise ValueError(f"--scenes {where}: no scene files (*.json) there")
    files = files[:trials] if trials else files
    names: dict[str, Path] = {}
    for file in files:
        name = load_scene(file)["name"]   # SceneError names the file and the field
        if name in names:
            raise ValueError(f"--scenes {where}: {file} and {names[name]} have the same scene name {name!r}")
        names[name] = file
    return folder.resolve().name, files


# rankers that may take minutes on a frame, and the seconds the orchestrator waits for them: the
# look-ahead oracle simulates k pushes and every follow-up of each (a measuring tool, not a robot's)
SLOW_RANKERS = {"oracle2": 900.0}


def ranker_env(ranker: str, weights: str | None, lengths: tuple[float, ...] | None = None,
               stop_rule: str | None = None) -> dict[str, str]:
    """The environment a private stack's services start with: the ranker, its weights and, where
    given, perception's push lengths and the orchestrator's stop rule."""
    from services.orchestrator.config import RANK_TIMEOUT_ENV
    from services.perception.config import LENGTHS_ENV

    env = {"SINGULATE_RANKER": ranker, "SINGULATE_RANKER_WEIGHTS": weights or ""}
    if ranker in SLOW_RANKERS:
        env[RANK_TIMEOUT_ENV] = repr(SLOW_RANKERS[ranker])
    if stop_rule:
        env[STOP_RULE_ENV] = stop_rule
    return env | ({LENGTHS_ENV: ",".join(repr(float(n)) for n in lengths)} if lengths else {})


def stack_differences(settings: dict[str, Any], lengths: tuple[float, ...] | None,
                      stop_rule: str | None) -> list[str]:
    """What a stack's services (settings_in_use) run otherwise than asked: perception's push
    lengths, the orchestrator's stop rule; nothing where the option was not given or the service
    does not say."""
    found = []
    proposed = settings.get("perception", {}).get("settings", {}).get("lengths")
    if lengths and proposed is not None and tuple(float(n) for n in proposed) != tuple(float(n) for n in lengths):
        found.append(f"--lengths {' '.join(map(str, lengths))}: the running stack's perception proposes "
                     f"{' '.join(map(str, proposed))}")
    rule = settings.get("orchestrator", {}).get("settings", {}).get("stop_rule")
    if stop_rule and rule is not None and rule != stop_rule:
        found.append(f"--stop-rule {stop_rule}: the running stack's orchestrator stops by {rule!r}")
    return found


def check_stack(settings: dict[str, Any], lengths: tuple[float, ...] | None, stop_rule: str | None) -> None:
    """A stack that runs otherwise than asked (``stack_differences``) is refused, saying how to start one."""
    from services.perception.config import LENGTHS_ENV

    differences = stack_differences(settings, lengths, stop_rule)
    if differences:
        raise ValueError("; ".join(differences) + f" (start it with {LENGTHS_ENV} or {STOP_RULE_ENV}, or let "
                                                  "bench start its own)")


def implementation_of(ranker: str) -> str:
    """The implementation name a ranker's liveliness token carries."""
    return f"{ranker}-privileged-ground-truth" if ranker in PRIVILEGED_RANKERS else ranker


def _check_ranker(session: zenoh.Session, config: SessionConfig, ranker: str) -> None:
    answering = {impl for role, impl in implementations_alive(session, config.keys) if role == "ranker"}
    if answering and implementation_of(ranker) not in answering:
        raise RuntimeError(f"the running stack's ranker is {sorted(answering)}, not {ranker!r}: stop it, or "
                           f"pass --ranker {sorted(answering)[0]}")


class Progress:
    """One line per trial, and a live bar on a terminal."""

    def __init__(self, total: int, label: str):
        self.total, self.label, self.done, self.success = total, label, 0, 0
        self.tty = sys.stderr.isatty()
        self.now = ""

    def event(self, event: dict[str, Any]) -> None:
        self.now = f"{event['trial_id']} push {event['push']}/{event['budget']}"
        self._draw()

    def finished(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.success += bool(record["success"])
        if self.tty:
            sys.stderr.write("\r\033[K")
        sys.stderr.write(f"[{self.done}/{self.total}] {record['trial_id']}: {record['termination']} after "
                         f"{record['pushes']} pushes, success {record['success']} ({record['time']['total']:.0f} s)\n")
        self._draw()

    def _draw(self) -> None:
        if not self.tty:
            return
        filled = int(30 * self.done / max(self.total, 1))
        sys.stderr.write(f"\r\033[K{self.label} [{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} "
                         f"success {self.success}  {self.now}")
        sys.stderr.flush()


def run_trials(session: zenoh.Session, config: SessionConfig, options: BenchOptions, run_dir: Path,
               after_trial: Callable[[dict[str, Any]], None] | None = None,
               watch: AliveWatch | None = None) -> list[dict[str, Any]]:
    """Run every scene not finished yet in ``run_dir``; returns all finished records. The first
    record that names the ranker which answered puts it in the manifest. ``after_trial`` sees
    each final record before the next trial starts (the soak benchmark's own check)."""
    keys = config.keys
    results = runs.ResultsLog(run_dir / runs.RESULTS)
    aborted = runs.ResultsLog(run_dir / runs.ABORTED)
    done = runs.finished_trials(run_dir)
    todo = [(path, perturb_scene(load_scene(path), options.seed)) for path in options.scenes]
    todo = [(path, scene) for path, scene in todo if scene["name"] not in done]
    if done:
        print(f"resuming {run_dir}: {len(done)} trials done, {len(todo)} to run", flush=True)
    progress = Progress(len(todo), (f"{options.set_name} " if options.set_name else "") + options.method
                        + (f" seed {options.seed}" if options.seed else ""))
    scene_files = {scene["name"]: _scene_file(path) for path, scene in todo}
    earlier: dict[str, int] = {}   # aborted attempts of a trial before its request now running

    def on_progress(sample: zenoh.Sample) -> None:
        try:
            progress.event(PROGRESS.decode(sample.payload.to_bytes(), keys.progress))
        except WireError as exc:
            log.warning("%s", exc)

    def on_attempt(sample: zenoh.Sample) -> None:   # an attempt the orchestrator aborts and reruns
        try:
            record = TRIAL_RECORD.decode(sample.payload.to_bytes(), keys.attempt)
        except WireError as exc:
            log.warning("%s", exc)
            return
        if record.get("trial_id") in scene_files:   # numbered within the request: renumber within the trial
            attempt = earlier.get(record["trial_id"], 0) + (record.get("attempt") or 1)
            aborted.append(record | {"scene_file": scene_files[record["trial_id"]], "attempt": attempt})

    watch = watch or AliveWatch(session, keys)
    subs = [session.declare_subscriber(keys.progress, on_progress),
            session.declare_subscriber(keys.attempt, on_attempt)]
    step = 1000 * len(done)
    ranker_seen = None
    try:
        for _path, scene in todo:
            record = _trial_until_final(session, keys, options, scene, step, watch, aborted, scene_files, earlier)
            results.append(record)
            step += 1000
            progress.finished(record)
            if record.get("ranker") and record["ranker"] != ranker_seen:
                ranker_seen = record["ranker"]
                runs.set_manifest_ranker(run_dir, ranker_seen)
            if after_trial is not None:
                after_trial(record)
    finally:
        for sub in subs:
            sub.undeclare()
        watch.close()
    return runs.final_records(run_dir)


def _scene_file(path: Path) -> str:
    return str(path.relative_to(REPO_ROOT) if path.is_relative_to(REPO_ROOT) else path)


def _trial_until_final(session: zenoh.Session, keys: Keys, options: BenchOptions, scene: dict[str, Any], step: int,
                       watch: AliveWatch, aborted: runs.ResultsLog, scene_files: dict[str, str],
                       earlier: dict[str, int]) -> dict[str, Any]:
    """One trial's final record: an attempt lost with the orchestrator runs again once it is back
    (``RERUNS.max_reruns`` at most, the orchestrator's own rule for the services it calls); any other
    abort is a try (``options.retries`` more). Attempts are numbered in order, whoever ran them
    again; ``reruns`` lists the aborted ones before."""
    tries = lost = 0
    reruns: list[dict[str, Any]] = []
    while True:
        earlier[scene["name"]] = len(reruns)
        if not watch.wait_up(("orchestrator",), RERUNS.wait_s, who=f"trial {scene['name']}"):
            record = _aborted(scene, options, f"the orchestrator was not up within {RERUNS.wait_s:.0f} s")
            record["missing"] = "orchestrator"
        else:
            record = _trial(session, keys, options, scene, step, watch)
        reruns += _numbered(record.get("reruns") or [], len(reruns))   # those the orchestrator ran again
        record |= {"scene_file": scene_files[scene["name"]], "attempt": len(reruns) + 1, "reruns": list(reruns)}
        if record["termination"] != "aborted":
            return record
        aborted.append(record)
        reruns.append(_rerun(record))
        if record.get("missing") == "orchestrator" and lost < RERUNS.max_reruns:
            lost += 1
            log.error("trial %s aborted: %s; it runs again when the orchestrator is back", scene["name"],
                      record["reason"])
            continue
        tries += 1
        log.error("trial %s aborted (try %d of %d): %s", scene["name"], tries, options.retries + 1,
                  record.get("reason"))
        if tries > options.retries:
            return record


RERUN_FIELDS = ("termination", "reason", "missing", "lost_at")


def _rerun(record: dict[str, Any]) -> dict[str, Any]:
    """An aborted attempt as the final record's ``reruns`` lists it."""
    return {"attempt": record["attempt"]} | {k: record[k] for k in RERUN_FIELDS if record.get(k) is not None}


def _numbered(entries: list[dict[str, Any]], before: int) -> list[dict[str, Any]]:
    """The orchestrator's reruns of one request, numbered after the ``before`` attempts of earlier ones."""
    return [{"termination": "aborted"} | entry | {"attempt": before + i + 1} for i, entry in enumerate(entries)]


def _aborted(scene: dict[str, Any], options: BenchOptions, reason: str) -> dict[str, Any]:
    spec = TrialSpec(trial_id=scene["name"], scene=scene, experiment=options.set_name, method=options.method,
                     referee_stop=options.referee_stop, seed=options.seed)
    return aborted_record(spec, reason)


def _trial(session: zenoh.Session, keys: Keys, options: BenchOptions, scene: dict[str, Any], step: int,
           watch: AliveWatch) -> dict[str, Any]:
    body = {"trial_id": scene["name"], "experiment": options.set_name, "method": options.method, "scene": scene,
            "referee_stop": options.referee_stop, "step": step, "seed": options.seed}
    began = time.monotonic()

    def orchestrator_lost() -> str | None:
        loss = watch.lost_since(("orchestrator",), began)
        return None if loss is None else "the orchestrator went away"

    try:
        return request(session, keys.trial, TRIAL_REQUEST, body, TRIAL_RECORD, timeout=TRIAL_TIMEOUT,
                       abort=orchestrator_lost)
    except (RequestError, WireError) as exc:  # the orchestrator itself failed: the trial runs again
        record = _aborted(scene, options, str(exc))
        loss = watch.lost_since(("orchestrator",), began, wait=LOSS_GRACE_S)
        if loss is not None:
            record |= {"missing": "orchestrator", "lost_at": round(loss.at, 4),
                       "reason": f"orchestrator ({loss.implementation}) lost during the trial: {exc}"}
        return record


def check_before_start(config: SessionConfig, options: BenchOptions) -> None:
    """Every name and flag checked before a stack starts or a run directory is made: the ranker
    (against what this checkout can start, or what is alive on the stack it joins), its weights,
    the viewer (a private stack's), the run directory. Raises ValueError saying what to change."""
    from singulate.client import running_stack
    from singulate.names import check_out, check_ranker, check_weights

    check_out(options.out)
    if options.lanes:
        if options.viewer:
            raise ValueError("--viewer serves a private stack's recording; lanes record into their own sink: "
                             "leave --viewer out")
        return
    alive = running_stack(config, ROLES)
    if alive is None:
        check_ranker(options.ranker, options.weights if options.weights_given else None)
        return
    if options.viewer:
        raise ValueError("--viewer serves a private stack's recording; the running stack records on its own "
                         "(watch it with rerun --connect): leave --viewer out")
    rankers = sorted(impl for role, impl in alive if role == "ranker")
    if implementation_of(options.ranker) not in rankers:
        raise ValueError(f"the running stack's ranker is {', '.join(rankers)}, not {options.ranker!r}: pass "
                         f"--ranker {rankers[0]}, or stop that stack")
    if options.weights and options.weights_given:
        check_weights(options.weights)


def bench(config: SessionConfig, options: BenchOptions) -> tuple[Path, list[dict[str, Any]]]:
    check_before_start(config, options)
    run_dir = options.out or REPO_ROOT / "runs" / f"{time.strftime('%Y%m%d-%H%M%S')}-{options.set_name}-" \
        f"{options.method}"   # trial_once always names its own
    run_config = {"experiment": options.experiment, "set": options.set_name, "seed": options.seed,
                  "privileged": options.ranker in PRIVILEGED_RANKERS,   # ground truth ranks the pushes
                  "ranker": options.ranker, "weights": options.weights,
                  "referee_stop": options.referee_stop, "scenes": [str(p) for p in options.scenes],
                  "lengths": list(options.lengths) if options.lengths else None, "stop_rule": options.stop_rule,
                  "lanes": options.lanes,
                  "retries": options.retries, "namespace": config.namespace, "settings": protocol_settings()}
    runs.write_manifest(run_dir, run_config)
    done = runs.finished_trials(run_dir)
    if options.lanes:
        from singulate.lane_runs import run_on_lanes

        left = sum(load_scene(path)["name"] not in done for path in options.scenes)
        run_on_lanes(config, options, run_dir, Progress(left, f"{options.set_name} {options.method} on lanes"))
    elif all(load_scene(path)["name"] in done for path in options.scenes):
        print(f"resuming {run_dir}: {len(done)} trials done, 0 to run", flush=True)
    else:
        recording = _recording_name(run_dir) if options.record else None
        env = ranker_env(options.ranker, options.weights, options.lengths, options.stop_rule)
        with connect(config, ROLES, run_dir if recording else None, env=env, recording=recording,
                     viewer=options.viewer) as session:
            _check_ranker(session, config, options.ranker)
            settings = _record_settings(session, config.keys, run_dir)
            check_stack(settings, options.lengths, options.stop_rule)
            run_trials(session, config, options, run_dir)
    runs.write_report([run_dir], run_dir)
    return run_dir, runs.final_records(run_dir)


def bench_seeds(config: SessionConfig, options: BenchOptions, seeds: list[int]) -> tuple[Path, dict[str, Any]]:
    """One run per seed, in ``OUT/seed-S/``, then ``summary.json`` and ``summary.md`` in ``OUT``."""
    root = options.out or REPO_ROOT / "runs" / f"{time.strftime('%Y%m%d-%H%M%S')}-{options.set_name}-" \
        f"{options.method}-seeds"
    by_seed = {}
    for seed in seeds:
        _, records = bench(config, replace(options, seed=seed, out=root / f"seed-{seed}"))
        by_seed[seed] = records
    result = runs.seeds_summary(by_seed) | {"set": options.set_name, "method": options.method}
    (root / "summary.json").write_text(json.dumps(result, indent=1) + "\n")
    (root / "summary.md").write_text(runs.seeds_markdown(options.method, options.set_name, result))
    return root, result


def protocol_settings() -> dict[str, Any]:
    """The protocol's constants in this checkout; each service's settings in use join them once
    the stack answers (``_record_settings``)."""
    from services.ranker import baseline
    from shared import singulation as referee

    return {
        "protocol": {"success_distance": referee.SUCCESS_DISTANCE, "budget_factor": referee.BUDGET_FACTOR,
                     "fallen_depth": referee.FALLEN_DEPTH},
        "baseline": {"free_space_scale": baseline.FREE_SPACE_SCALE, "match_distance": baseline.MATCH_DISTANCE},
    }


def _record_settings(session: zenoh.Session, keys: Keys, run_dir: Path) -> dict[str, Any]:
    """The settings each service of the joined stack runs with (NS/config/ROLE), into the manifest;
    a warning where the services that apply the positive threshold disagree on it."""
    in_use = settings_in_use(session, keys, ROLES)
    thresholds = {role: found["settings"]["positive_threshold"] for role, found in in_use.items()
                  if "positive_threshold" in found.get("settings", {})}
    if len(set(thresholds.values())) > 1:
        log.warning("the services disagree on the positive threshold: %s", thresholds)
    for role, found in in_use.items():
        if "error" in found:
            log.info("%s does not answer NS/config/%s (optional for a replacement service): the manifest records "
                     "no settings for it (%s)", role, role, found["error"])
    runs.update_manifest(run_dir, {"settings": protocol_settings() | in_use})
    return in_use


def _recording_name(run_dir: Path) -> str:
    """recording.rrd; a resumed run records its next session beside it, never over it."""
    if not (run_dir / "recording.rrd").exists():
        return "recording.rrd"
    k = 2
    while (run_dir / f"recording-{k}.rrd").exists():
        k += 1
    return f"recording-{k}.rrd"


def trial_once(config: SessionConfig, scene_path: Path, ranker: str, weights: str | None, referee_stop: bool,
               out: Path | None, viewer: bool = False, seed: int = 0,
               lengths: tuple[float, ...] | None = None) -> tuple[Path, dict[str, Any]]:
    """One trial of one scene file: a run of one scene (default directory runs/<run id>)."""
    options = BenchOptions(experiment=None, scenes=[scene_path], ranker=ranker, weights=weights, seed=seed,
                           out=out or REPO_ROOT / "runs" / new_run_id(), referee_stop=referee_stop, viewer=viewer,
                           lengths=lengths)
    run_dir, records = bench(config, options)
    name = load_scene(scene_path)["name"]
    found = [r for r in records if r["trial_id"] == name]
    return run_dir, found[0] if found else runs.ResultsLog(run_dir / runs.RESULTS).records()[-1]
