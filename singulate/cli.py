"""The ``singulate`` command: up, snapshot, proposals, push, trial, bench, collect, train, report,
scenes."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable
from urllib.parse import quote

from shared.experiments import EXPERIMENTS, experiment
from shared.protocol import STOP_RULES, check_threshold
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args

log = logging.getLogger("singulate")
DEFAULT_RANKER = "cnn"   # the learned ranker with its default weights (shared/push_cnn/network.DEFAULT_WEIGHTS)
POLICY_WEIGHTS = "a name in weights/, e.g. dense-f3, or a .pt file"   # collect's --weights, in its help and error


def positive(text: str) -> int:
    """A count that must be at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive count")
    return value


def count_or_all(text: str) -> int:
    """A count of processes: at least 1, or 0 for every CPU."""
    value = positive(text) if text.strip() != "0" else 0
    return value


def cmd_up(args: argparse.Namespace) -> int:
    from shared.client import request
    from shared.messages import ACK, RESET_REQUEST
    from shared.scene import SceneError, load_scene
    from shared.service import StopOnSignal
    from singulate.bench import ranker_env
    from singulate.launcher import Stack, StackOptions
    from singulate.names import check_out, check_ranker

    try:   # every name and file checked before anything starts
        check_ranker(args.ranker, args.weights)
        check_out(args.run_dir)
        scene = load_scene(args.scene) if args.scene else None
        options = StackOptions(namespace=args.namespace, router_port=args.router_port, rerun_port=args.rerun_port,
                               web_viewer_port=args.web_viewer_port, viewer=args.viewer, skip=tuple(args.skip),
                               run_dir=Path(args.run_dir) if args.run_dir else None,
                               extra_env=ranker_env(args.ranker, args.weights), lanes=args.lanes,
                               labeller=args.labeller)
        stack = Stack(options)
    except (ValueError, SceneError) as exc:
        log.error("%s", exc)
        return 2
    stop = StopOnSignal()
    with stack:
        print(f"singulate: run {options.run_id}, recording to {stack.run_dir / 'recording.rrd'}", flush=True)
        if args.viewer:
            print(f"singulate: watch live with   rerun --connect {stack.rerun_url}\n"
                  f"singulate: or in a browser   http://127.0.0.1:{args.web_viewer_port}"
                  f"?url={quote(stack.rerun_url, safe='')}", flush=True)
        try:
            stack.wait_ready(timeout=args.timeout)
        except RuntimeError as exc:
            log.error("%s", exc)
            return 1
        if args.skip:
            print(f"singulate: left out {', '.join(args.skip)}: start your own on "
                  f"{stack.session_config.connect[0]} (namespace {args.namespace})", flush=True)
        print(f"singulate: stack up ({', '.join(sorted(stack.roles_alive()))}); Ctrl-C stops it", flush=True)
        if scene is not None:
            from shared.session import open_session

            with open_session(stack.session_config) as session:
                ack = request(session, stack.session_config.keys.reset, RESET_REQUEST, {"scene": scene}, ACK,
                              timeout=120.0)
                print(f"singulate: scene {scene['name']} loaded, frame {ack.get('frame_id')}", flush=True)
        deadline = time.monotonic() + args.duration if args.duration else None
        while not stop.wait(0.5):   # the stack restarts whatever exits, and logs it
            if deadline and time.monotonic() > deadline:
                break
    print("singulate: stopped", flush=True)
    return 0


def cmd_lane(args: argparse.Namespace) -> int:
    from shared.service import StopOnSignal
    from shared.session import open_session
    from singulate.bench import ranker_env
    from singulate.lanes import claim_lane, lane_namespace
    from singulate.launcher import Stack, StackOptions
    from singulate.names import check_ranker

    try:
        check_ranker(args.ranker, args.weights)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    config = session_config_from_args(args)
    stop = StopOnSignal()
    with open_session(config) as session:   # holds the claim for as long as the lane runs
        index, token = (args.index, None) if args.index is not None else claim_lane(session, config.namespace)
        namespace = lane_namespace(config.namespace, index)
        options = StackOptions(namespace=namespace, join=config, rerun=False, labeller=args.labeller,
                               extra_env=ranker_env(args.ranker, args.weights))
        with Stack(options) as stack:
            try:
                stack.wait_ready(timeout=args.timeout)
            except RuntimeError as exc:
                log.error("%s", exc)
                return 1
            print(f"singulate: lane {namespace} up ({', '.join(sorted(stack.roles_alive()))}) on "
                  f"{','.join(config.connect)}; Ctrl-C stops it", flush=True)
            while not stop.wait(0.5):   # the stack restarts whatever exits, and logs it
                pass
        if token is not None:
            token.undeclare()
    print(f"singulate: lane {namespace} stopped", flush=True)
    return 0


def _run_tool(call: Callable[[], Any]) -> tuple[int, Any]:
    """(exit code, result) of a one-shot tool: 2 for a bad scene file, name or value (said before
    anything ran), 1 for a stack that failed it."""
    from shared.scene import SceneError

    try:
        return 0, call()
    except (SceneError, ValueError) as exc:
        log.error("%s", exc)
        return 2, None
    except (RuntimeError, TimeoutError) as exc:  # RequestError is a RuntimeError
        log.error("%s", exc)
        return 1, None


def cmd_snapshot(args: argparse.Namespace) -> int:
    from singulate.snapshot import snapshot

    code, meta = _run_tool(lambda: snapshot(args.scene, args.out, session_config_from_args(args)))
    if meta is not None:
        print(f"wrote {args.out}: frame {meta['frame_id']}, {len(meta['objects'])} objects")
    return code


def cmd_proposals(args: argparse.Namespace) -> int:
    from singulate.proposals import take_proposals

    code, doc = _run_tool(lambda: take_proposals(args.scene, args.out, session_config_from_args(args)))
    if doc is not None:
        segments = len({p["segment"] for p in doc["proposals"]})
        print(f"wrote {args.out}: frame {doc['frame_id']}, {len(doc['proposals'])} proposals on {segments} segments")
    return code


def cmd_push(args: argparse.Namespace) -> int:
    from singulate.names import check_out
    from singulate.push import push_scene

    try:
        check_out(args.out)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    record = Path(args.out) if args.out else None
    code, report = _run_tool(lambda: push_scene(args.scene, session_config_from_args(args), args.out, record))
    if report is None:
        return code
    if not report["planned"]:
        print(f"no plan for any of {len(report['attempts'])} proposals tried: {report['reason']}")
        for a in report["attempts"]:
            print(f"  proposal {a['proposal']} (score {a['score']:.2f}): {a['reason']}")
        return 1
    moved = ", ".join(f"{name} {100 * m['distance']:.1f} cm at {m['angle']:.0f} deg"
                      for name, m in report["moved"].items())
    status = "executed" if report["executed"] else f"stopped in {report['failed_part']}: {report['error']}"
    print(f"proposal {report['proposal']} planned for the {report['arm']} arm in {report['plan_s']:.2f} s "
          f"({len(report['attempts'])} tried), {status}; moved: {moved}")
    if record:
        print(f"recording: {record / 'recording.rrd'}")
    return 0 if report["executed"] else 1


def _print_record(record: dict, whole: bool = False) -> None:
    """The trial's one-line summary on stdout; with ``whole`` (``--json``), its record first."""
    if whole:
        print(json.dumps(record, indent=1))
    distances = ", ".join("-" if d is None else f"{100 * d:.1f}" for d in record.get("min_distance_after_push", []))
    print(f"{record['trial_id']}: {record['termination']} after {record['pushes']} of {record.get('budget')} pushes, "
          f"success {record['success']}; min pairwise distance after each push (cm): {distances or '-'}")


def cmd_trial(args: argparse.Namespace) -> int:
    from singulate.bench import trial_once

    try:
        lengths = _lengths(args)
    except ValueError as exc:
        log.error("--lengths: %s", exc)
        return 2
    code, result = _run_tool(lambda: trial_once(session_config_from_args(args), Path(args.scene), args.ranker,
                                                args.weights, not args.no_referee_stop,
                                                Path(args.out) if args.out else None, args.viewer,
                                                args.seed or 0, lengths))
    if result is None:
        return code
    run_dir, record = result
    _print_record(record, args.json)
    recordings = sorted(run_dir.glob("recording*.rrd"), key=lambda p: p.stat().st_mtime)
    print(f"run directory: {run_dir}")
    print(f"watch the recording with:  .venv/bin/rerun {recordings[-1]}" if recordings else
          "the running stack you joined records into its own run directory")
    return 0 if record["termination"] != "aborted" else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from shared.scene import SceneError
    from singulate.bench import BenchOptions, bench, bench_seeds, experiment_scenes, scene_set

    if args.seeds and args.seed is not None:
        log.error("--seed and --seeds: give one (--seeds S ... runs one run per seed)")
        return 2
    try:
        if args.scenes:
            set_name, scenes = scene_set(args.scenes, args.trials)
        else:
            set_name, scenes = f"exp{args.experiment}", experiment_scenes(args.experiment, args.trials)
        options = BenchOptions(experiment=args.experiment, scenes=scenes, set_name=set_name, seed=args.seed or 0,
                               ranker=args.ranker, weights=args.weights, out=Path(args.out) if args.out else None,
                               referee_stop=not args.no_referee_stop, record=not args.no_recording,
                               viewer=args.viewer, lengths=_lengths(args), stop_rule=args.stop_rule,
                               lanes=args.lanes)
        config = session_config_from_args(args)
        if args.seeds:
            code, result = _run_tool(lambda: bench_seeds(config, options, args.seeds))
        else:
            code, result = _run_tool(lambda: bench(config, options))
    except (ValueError, SceneError) as exc:
        log.error("%s", exc)
        return 2
    if result is None:
        return code
    run_dir = result[0]
    if args.seeds:
        print((run_dir / "summary.md").read_text(), end="")
        print(f"run directories: {run_dir}/seed-S; summary.json and summary.md in {run_dir}")
        return 0
    print((run_dir / "table.md").read_text(), end="")
    print(f"run directory: {run_dir} (results.jsonl, table.md, success_vs_pushes.png, recording.rrd)")
    return 0


def cmd_collect(args: argparse.Namespace) -> int:
    from singulate.collect import CollectOptions, collect

    if args.policy == "cnn" and not args.weights:
        log.error("--policy cnn needs --weights (%s)", POLICY_WEIGHTS)
        return 2
    if args.lookahead and not args.dense:
        log.error("--lookahead needs --dense")
        return 2
    try:
        if args.weights:
            from singulate.names import check_weights

            check_weights(args.weights)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    try:
        lengths = _lengths(args)
    except ValueError as exc:
        log.error("--lengths: %s", exc)
        return 2
    if args.objects and args.objects[0] > args.objects[1]:
        log.error("--objects: LOW %d is above HIGH %d", *args.objects)
        return 2
    options = CollectOptions(policy=args.policy, interactions=args.interactions, out=Path(args.out),
                             weights=args.weights, seed=args.seed, dense=args.dense, max_pushes=args.max_pushes,
                             workers=args.workers, verdicts=args.verdicts, family=args.family,
                             lookahead=args.lookahead, lengths=lengths,
                             objects=tuple(args.objects) if args.objects else None, lanes=args.lanes == "auto")
    if args.lanes and args.lookahead:
        log.error("--lookahead runs in this process only: not with --lanes")
        return 2
    if args.positive_threshold is not None:
        try:
            check_threshold(args.positive_threshold, "--positive-threshold")
        except ValueError as exc:
            log.error("%s", exc)
            return 2
        options.positive_threshold = args.positive_threshold
    if args.verdicts and not args.dense:
        log.error("--verdicts needs --dense")
        return 2
    try:
        code, figures = _run_tool(lambda: collect(session_config_from_args(args), options))
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    if figures is not None:
        print(json.dumps(figures))
    return code


def cmd_train(args: argparse.Namespace) -> int:
    from shared.push_cnn.training import TrainOptions, train

    given = {"epochs": args.epochs, "seed": args.seed, "limit": args.limit, "weight_decay": args.weight_decay,
             "keep": args.keep, "lr": args.lr, "init": args.init, "frame_loss": args.frame_loss,
             "dropout": args.dropout, "architecture": args.architecture, "teacher": args.teacher,
             "distill": args.distill, "rank_loss": args.rank_loss, "rank_temperature": args.rank_temperature,
             "stream": args.stream}
    if args.distill is not None and args.teacher is None:
        log.error("--distill needs --teacher")
        return 2
    options = TrainOptions(data=[Path(d) for d in args.data], out=Path(args.out), flip=not args.no_flip,
                           balanced=args.balanced, dense=args.dense,
                           **{name: value for name, value in given.items() if value is not None})
    from shared.push_cnn.network import WeightsError

    try:
        result = train(options)
    except (ValueError, OSError, WeightsError) as exc:
        log.error("%s", exc)
        return 2
    print(json.dumps(result["summary"]))
    return 0


def cmd_ensemble(args: argparse.Namespace) -> int:
    from shared.push_cnn.ensemble import make_ensemble
    from shared.push_cnn.network import WeightsError

    try:
        manifest = make_ensemble(args.weights, Path(args.out), mirror=args.mirror)
    except (ValueError, OSError, WeightsError) as exc:
        log.error("%s", exc)
        return 2
    print(json.dumps({"weights": args.out, "sha256": manifest["sha256"], "members": manifest["members"]}))
    return 0


def cmd_dataset_validate(args: argparse.Namespace) -> int:
    from shared.push_cnn import validation
    from shared.push_cnn.network import WeightsError

    try:
        validation.main(args.weights, [Path(d) for d in args.data], Path(args.plot) if args.plot else None,
                        Path(args.out) if args.out else None, args.limit, args.write_stop)
    except (ValueError, OSError, WeightsError) as exc:
        log.error("%s", exc)
        return 2
    return 0


def cmd_dataset_manifest(args: argparse.Namespace) -> int:
    from shared.push_cnn.dense import manifest

    try:
        document = manifest([Path(d) for d in args.data], args.limit)
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    text = json.dumps(document, indent=1) + "\n"
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    print(text, end="")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from singulate.runs import write_report
    from singulate.summaries import load_summaries, results_table

    if args.changed:
        return _report_changed(*args.changed)
    if bool(args.table) == bool(args.runs) or (args.runs and not args.out):
        log.error("report takes run directories and --out, or --table FOLDER of run summaries")
        return 2
    try:
        if args.table:
            if not Path(args.table).is_dir():
                raise ValueError(f"--table {args.table}: not a folder of run summaries")
            table = results_table(load_summaries(Path(args.table)))
            if args.readme:
                from singulate.summaries import with_table

                Path(args.readme).write_text(with_table(Path(args.readme).read_text(), table))
            print(table, end="")
            return 0
        table, figures = write_report([Path(d) for d in args.runs], Path(args.out))
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    print(table.read_text(), end="")
    print(f"wrote {table} and {', '.join(map(str, figures))}")
    return 0


def _report_changed(before: str, after: str) -> int:
    """The trials whose outcome differs between two run summaries, one line each."""
    from singulate.summaries import compare, load_summary

    try:
        a, b = load_summary(Path(before)), load_summary(Path(after))
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    changed = compare(a, b)
    print("\n".join(changed) if changed else "no trial changed outcome")
    print(f"{a['row']}: {a['success']}/{a['trials']} -> {b['row']}: {b['success']}/{b['trials']}; "
          f"{len(changed)} trials changed outcome, of {len(set(a['outcomes']) & set(b['outcomes']))} in both")
    return 0


def cmd_summarize(args: argparse.Namespace) -> int:
    from singulate.summaries import file_name, summarize

    out = Path(args.out)
    try:
        for run in args.runs:
            found = summarize(Path(run), args.row, args.order)
            out.mkdir(parents=True, exist_ok=True)
            target = out / file_name(found)
            target.write_text(json.dumps(found, indent=1) + "\n")
            print(f"{target}: {found['row']}, {found['set']} seed {found['seed']}: "
                  f"{found['success']}/{found['trials']}")
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    return 0


def cmd_conformance(args: argparse.Namespace) -> int:
    from shared.session import open_session
    from singulate.conformance import check_role, report

    config = session_config_from_args(args)
    with open_session(config) as session:
        checks = check_role(args.role, session, config.keys, allow_motion=args.allow_motion)
    print(report(checks, args.role))
    return 0 if all(c.ok for c in checks) else 1


def cmd_scenes_generate(args: argparse.Namespace) -> int:
    from services.simrobot.scenegen import generate_set

    recipe = {"set": None, "count": None, "objects": None, "family": "test", "seed": 0}
    if args.experiment:
        e = experiment(args.experiment)
        recipe = {"set": e.name, "count": e.scenes, "objects": e.objects, "family": e.family, "seed": e.seed}
    recipe |= {name: getattr(args, name) for name in recipe if getattr(args, name) is not None}
    missing = [f"--{name}" for name in ("set", "count", "objects") if recipe[name] is None]
    if missing:
        log.error("scenes generate needs --experiment N or %s", ", ".join(missing))
        return 2
    target = Path(args.out) / recipe["set"]
    if not args.force and target.is_dir() and any(target.glob("*.json")):
        log.error("%s already holds a scene set: pass --force to write over it, or another --out", target)
        return 2
    for path in generate_set(recipe["set"], recipe["count"], args.out, seed=recipe["seed"],
                             n_objects=recipe["objects"], family=recipe["family"]):
        print(path)
    return 0


def cmd_scenes_validate(args: argparse.Namespace) -> int:
    from shared.scene import SceneError, load_scene

    bad = 0
    for path in args.files:
        try:
            load_scene(path)
        except SceneError as exc:
            print(f"invalid: {exc}")
            bad += 1
    print(f"{len(args.files) - bad} valid, {bad} invalid")
    return 1 if bad else 0


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as package_version

    from shared.records import git_commit

    try:
        number = package_version("singulate")
    except PackageNotFoundError:
        number = "unknown"
    return f"singulate {number} (commit {git_commit() or 'unknown'})"


def cmd_list(args: argparse.Namespace) -> int:
    from singulate import names

    found = {"rankers": names.rankers, "weights": names.weights, "experiments": names.experiments}[args.what]()
    width = max((len(str(k)) for k in found), default=0)
    for name, what in found.items():
        print(f"{str(name):<{width}}  {what}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="singulate", description="Push-based object singulation stack.",
                                     formatter_class=DefaultsHelp)
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_up, _add_lane, _add_scene_tools, _add_push, _add_trial, _add_bench, _add_collect, _add_train,
                _add_ensemble, _add_report, _add_conformance, _add_dataset, _add_scenes, _add_list):
        add(sub)
    _show_defaults(parser)
    return parser


class DefaultsHelp(argparse.HelpFormatter):
    """Help that says each option's default, where it has one its text does not already give."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (not action.option_strings or "default" in text or action.default is None or action.default is False
                or action.default is argparse.SUPPRESS):
            return text
        return f"{text} (default: %(default)s)"


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    """Every --help shows each option's default, in every subcommand."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.formatter_class = DefaultsHelp
                _show_defaults(child)


def cmd_doctor(args: argparse.Namespace) -> int:
    from singulate.doctor import doctor

    return doctor()


def _add_list(sub: argparse._SubParsersAction) -> None:
    doc = sub.add_parser("doctor", help="check Python, the packages, the Vulkan driver, the weights and scenes")
    doc.set_defaults(func=cmd_doctor)
    listing = sub.add_parser("list", help="the names the commands take: rankers, weights or experiments")
    listing.add_argument("what", choices=("rankers", "weights", "experiments"), help="which names")
    listing.set_defaults(func=cmd_list)


def _add_lane(sub: argparse._SubParsersAction) -> None:
    lane = sub.add_parser("lane", help="one whole lane (the five services) joined to a running router "
                                       "(compose's lane service, a host of a cluster)")
    lane.add_argument("--index", type=int, help="run as NS-lane<I> (default: claim the lowest index no lane holds)")
    lane.add_argument("--ranker", default=DEFAULT_RANKER,
                      help="ranker implementation (`singulate list rankers`; default %(default)s)")
    lane.add_argument("--weights", help="the cnn ranker's weights (`singulate list weights`; default its own)")
    lane.add_argument("--labeller", action="store_true", help="also the privileged labeller, for `collect --lanes`")
    lane.add_argument("--timeout", type=float, default=300.0, help="seconds to wait for the services to come up")
    add_session_args(lane)
    lane.set_defaults(func=cmd_lane)


def _add_up(sub: argparse._SubParsersAction) -> None:
    up = sub.add_parser("up", help="run the stack of compose.yaml as local processes")
    up.add_argument("--scene", help="reset to this scene file once the stack is up")
    up.add_argument("--viewer", action="store_true", help="also serve a web viewer and print how to watch live")
    up.add_argument("--skip", action="append", default=[], metavar="NAME",
                    help="leave this service out (an outside implementation takes its place)")
    up.add_argument("--ranker", default=DEFAULT_RANKER,
                    help="ranker implementation (`singulate list rankers`; default %(default)s)")
    up.add_argument("--weights", help="the cnn ranker's weights (`singulate list weights`; default its own)")
    up.add_argument("--namespace", default="singulate", help="the key prefix NS of every topic (docs/protocol.md)")
    up.add_argument("--lanes", type=positive, default=0,
                    help="N whole stacks under NS-lane0 .. NS-lane<N-1> on one router, for `bench --lanes auto`")
    up.add_argument("--labeller", action="store_true",
                    help="also the privileged labeller (per lane): counterfactual labels for `collect --lanes auto`")
    up.add_argument("--router-port", type=int, default=7447, help="the Zenoh router's TCP port on 127.0.0.1")
    up.add_argument("--rerun-port", type=int, default=9876, help="the Rerun gRPC server's port")
    up.add_argument("--web-viewer-port", type=int, default=9090, help="the web viewer's port (with --viewer)")
    up.add_argument("--out", "--run-dir", dest="run_dir", help="run directory (default runs/<run id>)")
    up.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until Ctrl-C)")
    up.add_argument("--timeout", type=float, default=180.0, help="seconds to wait for the services to come up")
    up.set_defaults(func=cmd_up)


def _add_scene_tools(sub: argparse._SubParsersAction) -> None:
    """snapshot and proposals: reset to a scene, save what one service makes of it."""
    for name, text, func in (
            ("snapshot", "reset to a scene and save one frame (rgb.png, depth.npy, meta.json)", cmd_snapshot),
            ("proposals", "reset to a scene and save perception's segments and push proposals", cmd_proposals)):
        tool = sub.add_parser(name, help=text)
        tool.add_argument("--scene", required=True, help="a scene file (docs/scenes.md)")
        tool.add_argument("--out", required=True, help="the folder the files go in")
        add_session_args(tool)
        tool.set_defaults(func=func)


def _add_push(sub: argparse._SubParsersAction) -> None:
    push = sub.add_parser("push", help="reset to a scene, plan the best-ranked push and execute it")
    push.add_argument("--scene", required=True, help="a scene file (docs/scenes.md)")
    push.add_argument("--out", "--record", dest="out",
                      help="run directory: push.json, and the private stack's recording when no stack runs")
    add_session_args(push)
    push.set_defaults(func=cmd_push)


def _add_trial(sub: argparse._SubParsersAction) -> None:
    trial = sub.add_parser("trial", help="run one singulation trial on a scene and print how it ended")
    trial.add_argument("--scene", required=True, help="a scene file (docs/scenes.md)")
    trial.add_argument("--json", action="store_true", help="print the whole trial record (JSON) before the summary")
    _trial_args(trial)
    add_session_args(trial)
    trial.set_defaults(func=cmd_trial)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    bench = sub.add_parser("bench", help="run a scene set (a shipped experiment or your own); results.jsonl, "
                                         "table.md, a plot")
    which = bench.add_mutually_exclusive_group(required=True)
    which.add_argument("--experiment", type=int, choices=sorted(EXPERIMENTS), help="a shipped set: scenes/expN/")
    which.add_argument("--scenes", metavar="DIR_OR_GLOB",
                       help="any scene set: a folder of scene files (*.json), or a glob of them")
    bench.add_argument("--trials", type=positive, help="only the first N scenes (default all)")
    bench.add_argument("--seeds", type=int, nargs="+", metavar="S",
                       help="one run per seed, in OUT/seed-S/, and a summary (mean, spread, pooled interval; "
                            "default one run, of --seed)")
    bench.add_argument("--no-recording", action="store_true", help="no recording.rrd")
    bench.add_argument("--lanes", choices=("auto",),
                       help="spread the trials over every lane alive on the router (`singulate up --lanes N`), "
                            "one trial per lane at a time; lanes that come or go are used or left")
    bench.add_argument("--stop-rule", choices=STOP_RULES,
                       help="how the robot decides it is done: separation (the orchestrator's default: "
                            "perception sees every object 3.5 cm apart) or scores (the paper's: no proposal "
                            "scores positive); docs/protocol.md, Stop rules")
    _trial_args(bench)
    add_session_args(bench)
    bench.set_defaults(func=cmd_bench)


def _add_collect(sub: argparse._SubParsersAction) -> None:
    coll = sub.add_parser("collect", help="labelled push interactions for the Push-CNN (training scenes only)")
    coll.add_argument("--policy", choices=("random", "cnn"), required=True,
                      help="which pushes are executed: uniform random, or the cnn's best (needs --weights)")
    coll.add_argument("--interactions", type=positive, required=True, help="stop once DIR holds this many")
    coll.add_argument("--out", required=True, help="data directory; the same one again continues")
    coll.add_argument("--weights", help=f"the cnn policy's weights ({POLICY_WEIGHTS})")
    coll.add_argument("--seed", type=int, default=0, help="scene generation seed")
    coll.add_argument("--family", choices=("train", "val-shapes", "convex", "convex-val"), default="train",
                      help="object family: train or convex (docs/scenes.md), or val-shapes or convex-val (shapes "
                           "never trained on; every scene held out)")
    coll.add_argument("--dense", action="store_true",
                      help="also label every proposal of every frame by counterfactual push (privileged)")
    coll.add_argument("--max-pushes", type=positive, help="pushes per scene at most (default: the budget)")
    coll.add_argument("--objects", type=positive, nargs=2, metavar=("LOW", "HIGH"),
                      help="objects per scene, drawn uniformly from LOW to HIGH (default: 3 8 for train and "
                           "val-shapes, 2 10 for convex and convex-val)")
    coll.add_argument("--workers", type=count_or_all,
                      help="counterfactual processes with --dense (default, and 0: the CPU count)")
    coll.add_argument("--verdicts", action="store_true",
                      help="with --dense: the planner's verdict on each proposal of held-out scenes' frames")
    coll.add_argument("--lookahead", action="store_true",
                      help="with --dense: also the look-ahead oracle's values (its best two-push path through each "
                           "of a frame's top proposals; privileged, about half a minute a frame)")
    coll.add_argument("--lengths", type=float, nargs="+", metavar="M",
                      help="the push lengths perception proposes, in m (default its own, 0.2 0.1 0.05)")
    coll.add_argument("--positive-threshold", type=float,
                      help="the policy's positive threshold on scores (default: SINGULATE_POSITIVE_THRESHOLD, "
                           "else 0.5); a small one, e.g. 1e-6, never stops for want of a positive proposal, "
                           "so the frames where it would have stopped are labelled too")
    coll.add_argument("--lanes", choices=("auto",),
                      help="spread the scenes over every lane alive on the router (`singulate up --lanes N "
                           "--labeller`), one scene per lane at a time; each lane's labeller labels its frames "
                           "(else this process's workers); the data are those of one stack")
    add_session_args(coll)
    coll.set_defaults(func=cmd_collect)


def _add_train(sub: argparse._SubParsersAction) -> None:
    tr = sub.add_parser("train", help="train the Push-CNN on collected data (the paper's settings)")
    tr.add_argument("--data", nargs="+", required=True, help="data directories of singulate collect")
    tr.add_argument("--out", required=True, help="weights file (.pt); its manifest goes beside it (.json)")
    # no defaults here: an option not given keeps shared/push_cnn/training.TrainOptions' default
    tr.add_argument("--epochs", type=positive, help="passes over the data (default 25)")
    tr.add_argument("--seed", type=int, help="torch and shuffling seed (default 0)")
    tr.add_argument("--limit", type=positive, help="use only the first N interactions of each directory")
    tr.add_argument("--no-flip", action="store_true", help="no mirroring of inputs about the push line")
    tr.add_argument("--balanced", action="store_true", help="weigh positives by negatives / positives")
    tr.add_argument("--dense", action="store_true",
                    help="train on every proposal's counterfactual label (data of collect --dense)")
    tr.add_argument("--weight-decay", type=float, help="Adam's L2 penalty (default 0)")
    tr.add_argument("--lr", type=float, help="Adam's learning rate (default 0.001)")
    tr.add_argument("--init", help="fine-tune: start from these weights (a name in weights/ or a .pt file) "
                                   "instead of a uniform initialisation")
    tr.add_argument("--frame-loss", type=float,
                    help="with --dense: add this weight of a per-frame ranking loss (positives first in their "
                         "frame), with batches of whole frames (default 0: none)")
    tr.add_argument("--rank-loss", type=float,
                    help="with --dense: add this weight of a listwise ranking loss per frame, softmax(logits) "
                         "against softmax(proposal_value / 0.05), with batches of whole frames (default 0: none; "
                         "data collected since push lengths)")
    tr.add_argument("--rank-temperature", type=float,
                    help="with --rank-loss: the target's temperature on the value scale, softmax(value / T) "
                         "(default 0.05; smaller puts more of the target on each frame's best proposals)")
    tr.add_argument("--architecture", choices=("push-cnn-1", "push-cnn-1-bn", "push-cnn-2"),
                    help="of a new network: the paper's (default), the same with batch normalisation after "
                         "each convolution, or push-cnn-2, which also reads each push's length (a fine-tuning "
                         "keeps its weights' own, but --init of push-cnn-1 weights with push-cnn-2 widens them)")
    tr.add_argument("--dropout", type=float,
                    help="drop this share of the hidden fully connected units while training (default 0); "
                         "the weights and the ranker are unchanged by it")
    tr.add_argument("--teacher", help="distil: mix these weights' probabilities (a name in weights/ or a .pt, "
                                      "an ensemble too) into the training targets")
    tr.add_argument("--distill", type=float,
                    help="with --teacher: the teacher's share of each training target (default 0.5)")
    tr.add_argument("--keep", choices=("last", "best"),
                    help="the last epoch's weights (default), or the epoch of least validation loss")
    tr.add_argument("--stream", metavar="auto|off|FILE",
                    help="with --dense: write the inputs to FILE and train from it memory-mapped, a batch at a "
                         "time; auto (default) does so, beside --out, when they would take over half the memory "
                         "available; off holds them in memory (the weights are the same either way)")
    tr.set_defaults(func=cmd_train)


def _add_report(sub: argparse._SubParsersAction) -> None:
    report = sub.add_parser("report", help="table.md (all rows) and a success-vs-pushes plot per experiment "
                                           "of run directories")
    report.add_argument("runs", nargs="*", help="run directories (several methods share one plot)")
    report.add_argument("--out", help="where table.md and the plots go (with run directories)")
    report.add_argument("--table", metavar="FOLDER",
                        help="instead: print the results table of the run summaries in FOLDER (the README's: "
                             "docs/results/runs)")
    report.add_argument("--readme", metavar="FILE", help="with --table: also write it into FILE between its markers")
    report.add_argument("--changed", nargs=2, metavar=("BEFORE", "AFTER"),
                        help="instead: the trials whose outcome differs between two run summaries (.json)")
    report.set_defaults(func=cmd_report)
    summ = sub.add_parser("summarize", help="a compact summary of each run directory, to commit (run directories "
                                            "stay out of git)")
    summ.add_argument("runs", nargs="+", help="run directories")
    summ.add_argument("--out", default="docs/results/runs", help="folder of summaries (default docs/results/runs)")
    summ.add_argument("--row", help="the row's name in the results table (default: the method and its lengths)")
    summ.add_argument("--order", type=int, default=50, help="where the row stands in the table (default 50)")
    summ.set_defaults(func=cmd_summarize)


def _add_conformance(sub: argparse._SubParsersAction) -> None:
    conf = sub.add_parser(
        "conformance", help="check a running implementation of a role against the protocol",
        description="Check whatever implements ROLE on a running stack against docs/protocol.md: its liveliness "
                    "token, every message's schema and version, the refusal of bad input (an error reply and a "
                    "report on NS/errors/ROLE), what its answers mean, and that it still serves afterwards. The "
                    "perception and planner checks publish synthetic frames on NS/robot/frame: run them when no "
                    "trial is running. Exit status 0 when every check that ran passed.")
    conf.add_argument("--role", choices=("simrobot", "perception", "ranker", "planner", "orchestrator"),
                      default="ranker", help="the role to check (default ranker)")
    conf.add_argument("--allow-motion", action="store_true",
                      help="also run the checks that move an arm (simrobot: small motions near home and an abort; "
                           "orchestrator: a trial of one push); without it they are reported as skipped. The robot "
                           "may be a real one: keep clear of it")
    add_session_args(conf)
    conf.set_defaults(func=cmd_conformance)


def _add_ensemble(sub: argparse._SubParsersAction) -> None:
    en = sub.add_parser("ensemble", help="one weights file whose network averages the logits of several "
                                         "(shared/push_cnn/ensemble.py)")
    en.add_argument("--weights", nargs="+", required=True, help="the members: names in weights/ or .pt files")
    en.add_argument("--out", required=True, help="the ensemble's .pt (its manifest goes beside it)")
    en.add_argument("--mirror", action="store_true",
                    help="also average each member's logits on every input mirrored about the push line "
                         "(twice the ranking time; one member is then enough)")
    en.set_defaults(func=cmd_ensemble)


def _add_dataset(sub: argparse._SubParsersAction) -> None:
    data = sub.add_parser("dataset", help="data sets of singulate collect").add_subparsers(dest="dataset_command",
                                                                                          required=True)
    man = data.add_parser("manifest", help="a data set's sha256 (contents in a documented order), counts, rates")
    man.add_argument("data", nargs="+", help="data directories, in order")
    man.add_argument("--out", help="also write it here (e.g. data/manifests/NAME.json)")
    man.add_argument("--limit", type=positive, help="only the first N interactions of each directory")
    man.set_defaults(func=cmd_dataset_manifest)
    check = data.add_parser("validate", help="held-out validation of Push-CNN weights on dense data: AP, top-1, "
                                             "AP on executed pushes, reliability (shared/push_cnn/validation.py)")
    check.add_argument("data", nargs="+", help="dense data directories (their validation scenes are used)")
    check.add_argument("--weights", nargs="+", required=True, help="vanilla, aggregated or weights files")
    check.add_argument("--plot", help="reliability plot (.png)")
    check.add_argument("--out", help="also write every figure here (.json)")
    check.add_argument("--limit", type=positive, help="only the first N interactions of each directory")
    check.add_argument("--write-stop", action="store_true",
                       help="write the stop threshold the rule gives on this set into each weights' manifest")
    check.set_defaults(func=cmd_dataset_validate)


def _add_scenes(sub: argparse._SubParsersAction) -> None:
    scenes = sub.add_parser("scenes", help="make or check scene files").add_subparsers(dest="scenes_command",
                                                                                      required=True)
    gen = scenes.add_parser("generate", help="settled cluttered scenes from a seed")
    gen.add_argument("--experiment", type=int, choices=sorted(EXPERIMENTS),
                     help="a shipped experiment's set from its recipe (shared/experiments.py); the flags below "
                          "override it")
    gen.add_argument("--set", help="name of the set, e.g. exp1")
    gen.add_argument("--count", type=positive, help="scenes in the set (default: --experiment's)")
    gen.add_argument("--objects", type=positive, help="objects in each pile (default: --experiment's)")
    gen.add_argument("--family", choices=("test", "test-sponges", "train", "val-shapes", "convex", "convex-val"),
                     help="the shapes drawn from (docs/scenes.md; default: --experiment's, else test)")
    gen.add_argument("--seed", type=int, help="the generator's seed (default: --experiment's, else 0)")
    gen.add_argument("--out", default="scenes", help="the folder the set's folder goes in")
    gen.add_argument("--force", action="store_true", help="write over a set that is already there")
    gen.set_defaults(func=cmd_scenes_generate)
    val = scenes.add_parser("validate", help="check scene files")
    val.add_argument("files", nargs="+", help="scene files (docs/scenes.md)")
    val.set_defaults(func=cmd_scenes_validate)


def _lengths(args: argparse.Namespace) -> tuple[float, ...] | None:
    """``--lengths``, checked as perception checks its setting (a ValueError names what is wrong)."""
    if not getattr(args, "lengths", None):
        return None
    from services.perception.config import PerceptionConfig

    return PerceptionConfig(lengths=tuple(args.lengths)).lengths


def _trial_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ranker", default=DEFAULT_RANKER,
                        help="ranker implementation: cnn (default: the learned one), baseline, random, or the "
                             "privileged oracle and oracle2, which look one and two pushes ahead in ground truth "
                             "(`singulate list rankers`)")
    parser.add_argument("--lengths", type=float, nargs="+", metavar="M",
                        help="the push lengths perception proposes, in m (default its own, 0.2 0.1 0.05; "
                             "0.2 alone: the paper's one length)")
    parser.add_argument("--weights", help="the cnn ranker's weights (`singulate list weights`; default its own)")
    parser.add_argument("--out", help="run directory (default runs/<run id>); the same one again resumes")
    parser.add_argument("--seed", type=int,
                        help="the run's seed: every random choice draws from it (default 0; not 0: starts "
                             "perturbed a little)")
    parser.add_argument("--no-referee-stop", action="store_true",
                        help="do not end a trial at its first successful check: the robot decides when to stop")
    parser.add_argument("--viewer", action="store_true",
                        help="when no stack runs: serve a web viewer on the private stack's recording")


def main(argv: list[str] | None = None) -> int:
    setup_logging()
    args = build_parser().parse_args(argv)
    # a tool stopped with SIGTERM (kill, pkill) unwinds as on Ctrl-C, so the private stack it
    # started stops with it instead of living on (``up`` sets its own handler)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        return args.func(args)
    except BrokenPipeError:   # stdout closed by its reader (| head): nothing more to say
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
