"""Multi-lane soak (``soak.py --lanes N``): one run over N lanes while services are killed, the
router restarts and a lane is cut off from it; every record must equal its fault-free twin.

    sudo python benchmarks/soak.py --lanes 3 --trials 500 --kills 50 --router-restarts 5 \
        --partitions 1 [--seed 0] [--out runs/soak-lanes]

It needs root (``ip netns``). Each lane is ``singulate lane --index i`` in its own network
namespace ``singulate-soak<i>``, joined to this host by a veth pair (10.77.<i+1>.1 here,
.2 there); the router runs here and listens on every pair, so all of a lane's traffic (its
services talk through the router) crosses its veth, and a partition (the pair's link set down
for ``--partition-s``) is a real cut. The scenes are generated, seeded, from the training family
(``scenes generate --family convex``: half of 3 objects, half of 5).

Two phases, each its own run directory under OUT, each resumable (the same command again):
1. ``reference``: the trials over the lanes with no faults. Each process's resident memory is
   sampled after every trial: its slope (MB per 100 trials, fitted after the first
   ``WARMUP_TRIALS``) is the leak figure.
2. ``faults``: the same trials, with the faults at seeded trial counts (``faults.jsonl`` keeps
   what was done, so a resumed run goes on with the plan). A kill is a SIGKILL of one service
   of the lane that just finished a trial, 0.2-3 s into its next one; the roles take turns.

A record is ``wrong`` when it differs from the same trial's reference record with timings, ids,
the lane and the attempts aside. Detection (``detection_s``): a fault to the first aborted attempt
of its lane(s) that names a loss after it (its ``lost_at``; a kill's, the killed role's); a fault
that hit an idle lane aborts nothing. ``gone_s``: a fault's start to the first poll (every
0.2 s) at which the router no longer shows its lane(s) whole, every role's liveliness token up.
Recovery (``recovery_s``): the fault's end (the kill sent, the router up again, the link up) to
its lane(s) whole again. Prints one line of JSON.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.memory import resident_mb  # noqa: E402
from shared.scene import load_scene  # noqa: E402
from shared.session import SessionConfig, open_session  # noqa: E402
from singulate import runs  # noqa: E402
from singulate.bench import BenchOptions  # noqa: E402
from singulate.compose import REPO_ROOT  # noqa: E402
from singulate.lane_runs import run_on_lanes  # noqa: E402
from singulate.lanes import ROLES, lane_namespace, lane_roles  # noqa: E402
from singulate.launcher import free_port, port_open  # noqa: E402

BASE = "soak"
WARMUP_TRIALS = 50      # the memory slope is fitted after these (caches and pools fill first)
RECOVERY_WAIT_S = 300.0
VOLATILE = {"time", "started", "finished", "lane", "attempt", "reruns", "scene_file"}


def run(*argv: str, check: bool = True) -> None:
    subprocess.run(argv, check=check, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class Network:
    """Lane i's namespace ``singulate-soak<i>`` and its veth pair to this host."""

    def __init__(self, lanes: int):
        self.lanes = lanes

    @staticmethod
    def name(i: int) -> str:
        return f"singulate-soak{i}"

    @staticmethod
    def here(i: int) -> str:
        return f"10.77.{i + 1}.1"

    def __enter__(self) -> "Network":
        for i in range(self.lanes):
            self._remove(i)
            host, peer, ns = f"sk{i}h", f"sk{i}n", self.name(i)
            run("ip", "netns", "add", ns)
            run("ip", "link", "add", host, "type", "veth", "peer", "name", peer)
            run("ip", "link", "set", peer, "netns", ns)
            run("ip", "addr", "add", f"{self.here(i)}/24", "dev", host)
            run("ip", "link", "set", host, "up")
            run("ip", "netns", "exec", ns, "ip", "addr", "add", f"10.77.{i + 1}.2/24", "dev", peer)
            run("ip", "netns", "exec", ns, "ip", "link", "set", peer, "up")
            run("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
        return self

    def cut(self, i: int) -> None:
        run("ip", "link", "set", f"sk{i}h", "down")

    def heal(self, i: int) -> None:
        run("ip", "link", "set", f"sk{i}h", "up")

    def _remove(self, i: int) -> None:
        run("ip", "link", "del", f"sk{i}h", check=False)
        run("ip", "netns", "del", self.name(i), check=False)

    def __exit__(self, *exc: object) -> None:
        for i in range(self.lanes):
            self._remove(i)


def env() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])))


class Processes:
    """The router (here) and the lanes (each in its namespace); each process's output in OUT/logs."""

    def __init__(self, lanes: int, ranker: str, logs: Path):
        self.lanes, self.ranker, self.logs = lanes, ranker, logs
        self.port = free_port()
        self.router: subprocess.Popen | None = None
        self.lane_procs: list[subprocess.Popen] = []
        self.router_starts = 0
        logs.mkdir(parents=True, exist_ok=True)

    def _spawn(self, argv: list[str], log_name: str) -> subprocess.Popen:
        out = open(self.logs / log_name, "a")
        return subprocess.Popen(argv, env=env(), cwd=REPO_ROOT, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)

    def start_router(self) -> None:
        listen = [f"tcp/127.0.0.1:{self.port}"] + [f"tcp/{Network.here(i)}:{self.port}" for i in range(self.lanes)]
        argv = [sys.executable, "-m", "singulate.router"] + [a for e in listen for a in ("--listen", e)]
        self.router = self._spawn(argv, "router.log")
        self.router_starts += 1
        deadline = time.monotonic() + 30
        while not port_open(self.port):
            if time.monotonic() > deadline:
                raise RuntimeError("the router did not come up")
            time.sleep(0.05)

    def kill_router(self) -> None:
        assert self.router is not None
        os.killpg(self.router.pid, signal.SIGKILL)
        self.router.wait()

    def start_lanes(self) -> None:
        for i in range(self.lanes):
            argv = ["ip", "netns", "exec", Network.name(i), sys.executable, "-m", "singulate.cli", "lane",
                    "--index", str(i), "--namespace", BASE, "--ranker", self.ranker,
                    "--connect", f"tcp/{Network.here(i)}:{self.port}"]
            self.lane_procs.append(self._spawn(argv, f"lane{i}.log"))

    def lane_pids(self, i: int) -> dict[str, int]:
        """Lane i's supervisor (``lane``) and each of its services' processes, by role."""
        found = {"lane": self.lane_procs[i].pid}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except (OSError, IndexError, ValueError):
                continue
            if ppid == found["lane"] and len(argv) > 2 and argv[1] == b"-m":
                module = argv[2].decode()
                role = module.split(".")[1] if module.startswith("services.") else module
                found[role] = int(entry)
        return found

    def pids(self) -> dict[str, int]:
        """Every process of the soak: ``router`` and ``lane<i>.<role>``."""
        found = {"router": self.router.pid} if self.router is not None else {}
        for i in range(len(self.lane_procs)):
            found |= {f"lane{i}.{role}": pid for role, pid in self.lane_pids(i).items()}
        return found

    def stop(self) -> None:
        for proc in self.lane_procs + ([self.router] if self.router is not None else []):
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)


class Memory:
    """Each process's resident memory after every trial, appended to ``memory.jsonl``."""

    def __init__(self, processes: Processes, path: Path):
        self.processes, self.path = processes, path

    def sample(self, trials_done: int) -> None:
        row = {"trials": trials_done, "rss_mb": {}}
        for name, pid in self.processes.pids().items():
            if (mb := resident_mb(pid)) is not None:
                row["rss_mb"][name] = [pid, round(mb, 2)]
        with open(self.path, "a") as fh:
            fh.write(json.dumps(row) + "\n")


def memory_slopes(path: Path) -> dict[str, dict[str, Any]]:
    """Per process name, the slope of its longest-lived pid's memory against trials (MB per 100
    trials, least squares after ``WARMUP_TRIALS``), with its first and last sample."""
    series: dict[str, dict[int, list[tuple[int, float]]]] = {}
    for line in path.read_text().splitlines() if path.exists() else []:
        row = json.loads(line)
        for name, (pid, mb) in row["rss_mb"].items():
            series.setdefault(name, {}).setdefault(pid, []).append((row["trials"], mb))
    slopes = {}
    for name, by_pid in sorted(series.items()):
        samples = max(by_pid.values(), key=len)
        warm = [(t, mb) for t, mb in samples if t > WARMUP_TRIALS] or samples
        t, mb = np.array(warm, dtype=float).T
        slope = float(np.polyfit(t, mb, 1)[0]) * 100 if len(t) > 2 and np.ptp(t) > 0 else None
        slopes[name] = {"mb_per_100_trials": None if slope is None else round(slope, 3),
                        "first_mb": samples[0][1], "last_mb": samples[-1][1], "samples": len(samples)}
    return slopes


def fault_plan(trials: int, lanes: int, kills: int, restarts: int, partitions: int, seed: int
               ) -> list[dict[str, Any]]:
    """The faults in order, each at a trial count (the faults phase's finished trials) drawn with
    the seed, spread over the run; the kills' roles in shuffled turns, so every role is killed.
    A kill hits the lane that finished the trial which set it off; a partition cuts a drawn lane."""
    rng = random.Random(seed)
    kinds = ["kill"] * kills + ["router"] * restarts + ["partition"] * partitions
    rng.shuffle(kinds)
    counts = sorted(rng.sample(range(5, max(trials - 5, len(kinds) + 6)), len(kinds)))
    roles = [role for _ in range(0, kills, len(ROLES)) for role in rng.sample(ROLES, len(ROLES))]
    plan = []
    for kind, at in zip(kinds, counts):
        plan.append({"kind": kind, "at_trial": at, "delay_s": round(rng.uniform(0.2, 3.0), 3),
                     "lane": rng.randrange(lanes)} | ({"role": roles.pop(0)} if kind == "kill" else {}))
    return plan


def lanes_whole(session: Any, lanes: int) -> set[int]:
    """The lane indices whose every role has its token up on the router now."""
    try:
        found = lane_roles(session, BASE, timeout=1.0)
    except Exception:   # the router is away: no lane is whole
        return set()
    return {i for i in range(lanes) if set(ROLES) <= found.get(lane_namespace(BASE, i), set())}


class Gone(threading.Thread):
    """From a fault on, the first time (time.time()) the router no longer shows a lane of
    ``affected`` whole: the fault as the lanes' liveliness shows it; None if it never did."""

    def __init__(self, session: Any, lanes: int, affected: set[int]):
        super().__init__(daemon=True)
        self.session, self.lanes, self.affected = session, lanes, affected
        self.at: float | None = None
        self.done = threading.Event()
        self.start()

    def run(self) -> None:
        while self.at is None and not self.done.is_set():
            if not self.affected <= lanes_whole(self.session, self.lanes):
                self.at = time.time()
            self.done.wait(0.2)

    def stop(self) -> float | None:
        self.done.set()
        self.join()
        return self.at


class Faults:
    """Makes the planned faults one at a time as the faults phase's trials finish, and writes each,
    with the time its lanes took to be whole again, to ``faults.jsonl``."""

    def __init__(self, plan: list[dict[str, Any]], path: Path, processes: Processes, network: Network,
                 session: Any, partition_s: float):
        self.path, self.processes, self.network, self.session = path, processes, network, session
        self.partition_s = partition_s
        done = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
        self.plan = plan[len(done):]   # a resumed run goes on with the plan
        self.lock = threading.Lock()
        self.threads: list[threading.Thread] = []

    def on_trial(self, trials_done: int, record: dict[str, Any]) -> None:
        while self.plan and self.plan[0]["at_trial"] <= trials_done:
            fault = dict(self.plan.pop(0))
            if fault["kind"] == "kill":
                fault["lane"] = int(record["lane"].rsplit("lane", 1)[1])
            thread = threading.Thread(target=self._make, args=(fault,), daemon=True)
            thread.start()
            self.threads.append(thread)

    def _make(self, fault: dict[str, Any]) -> None:
        time.sleep(fault["delay_s"])
        with self.lock:   # one at a time: a restart during a partition would blur both figures
            lanes = self.processes.lanes
            affected = set(range(lanes)) if fault["kind"] == "router" else {fault["lane"]}
            fault["at"] = time.time()
            gone = Gone(self.session, lanes, affected)
            if fault["kind"] == "kill":
                pid = self.processes.lane_pids(fault["lane"]).get(fault["role"])
                if pid is None:
                    fault["skipped"] = f"lane{fault['lane']} had no {fault['role']} process"
                else:
                    os.kill(pid, signal.SIGKILL)
                    fault["pid"] = pid
            elif fault["kind"] == "router":
                self.processes.kill_router()
                time.sleep(1.0)
                self.processes.start_router()
            else:
                self.network.cut(fault["lane"])
                time.sleep(self.partition_s)
                self.network.heal(fault["lane"])
            fault["ended"] = time.time()
            fault["recovery_s"] = self._until_whole(affected, fault["ended"])
            gone_at = gone.stop()
            fault["gone_s"] = None if gone_at is None else round(gone_at - fault["at"], 3)
            with open(self.path, "a") as fh:
                fh.write(json.dumps(fault) + "\n")
            print(f"fault {fault['kind']} {fault.get('role', '')} lane {fault['lane']}: whole again "
                  f"{fault['recovery_s']} s after", flush=True)

    def _until_whole(self, affected: set[int], since: float) -> float | None:
        """Seconds from ``since`` until every affected lane is whole on the router (None: not in
        ``RECOVERY_WAIT_S``). A kill's restart takes at least the stack's 1 s backoff."""
        time.sleep(0.2)
        while time.time() - since < RECOVERY_WAIT_S:
            if affected <= lanes_whole(self.session, self.processes.lanes):
                return round(time.time() - since, 3)
            time.sleep(0.2)
        return None

    def join(self) -> None:
        for thread in self.threads:
            thread.join()


class Tracker:
    """What ``run_on_lanes`` calls with every finished record: the memory sample, then the faults."""

    def __init__(self, done: int, memory: Memory, faults: Faults | None):
        self.done, self.memory, self.faults = done, memory, faults

    def finished(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.memory.sample(self.done)
        if self.faults is not None:
            self.faults.on_trial(self.done, record)
        if self.done % 25 == 0:
            print(f"{self.done} trials finished", flush=True)


def run_phase(run_dir: Path, scenes: list[Path], ranker: str, processes: Processes,
              faults: Faults | None) -> dict[str, Any]:
    """The scenes over the lanes into ``run_dir`` (resumed if begun); trials run and wall time."""
    options = BenchOptions(experiment=None, scenes=scenes, ranker=ranker, out=run_dir, record=False,
                           set_name="soak", lanes="auto")
    if not (run_dir / "manifest.json").exists():
        runs.write_manifest(run_dir, {"benchmark": "soak-lanes", "ranker": ranker, "lanes": "auto",
                                      "scenes": [str(p) for p in scenes], "referee_stop": True})
    done = len(runs.finished_trials(run_dir))
    config = SessionConfig(connect=[f"tcp/127.0.0.1:{processes.port}"], namespace=BASE)
    began = time.monotonic()
    run_on_lanes(config, options, run_dir, Tracker(done, Memory(processes, run_dir / "memory.jsonl"), faults))
    if faults is not None:
        faults.join()
    return {"trials_run": len(runs.finished_trials(run_dir)) - done, "wall_s": round(time.monotonic() - began, 1)}


def comparable(record: dict[str, Any]) -> dict[str, Any]:
    """A record without what may differ between two runs of one trial: timings, ids, lane, attempts."""
    kept = {k: v for k, v in record.items() if k not in VOLATILE}
    kept["after_push"] = [{k: v for k, v in push.items() if k != "frame_id"} for push in record.get("after_push", [])]
    return kept


def differences(reference: dict[str, Any], other: dict[str, Any]) -> list[str]:
    a, b = comparable(reference), comparable(other)
    return [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def make_scenes(where: Path, trials: int, seed: int) -> list[Path]:
    """``trials`` seeded scenes of the training family: the first half of 3 objects, then 5."""
    sets = (("soak3", 3, trials // 2), ("soak5", 5, trials - trials // 2))
    for k, (name, objects, count) in enumerate(sets):
        if count and not (where / name).is_dir():
            run(sys.executable, "-m", "singulate.cli", "scenes", "generate", "--family", "convex", "--set", name,
                "--objects", str(objects), "--count", str(count), "--seed", str(1000 * seed + k), "--out", str(where))
    paths = [p for name, _, _ in sets for p in sorted((where / name).glob("*.json"))]
    if len(paths) != trials:
        raise SystemExit(f"{where} holds {len(paths)} scenes, not {trials}: pass a new --out")
    return paths


def percentiles(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"p50": None, "p95": None, "n": 0}
    return {"p50": round(float(np.percentile(values, 50)), 3), "p95": round(float(np.percentile(values, 95)), 3),
            "n": len(values)}


def detection_s(fault: dict[str, Any], aborted: list[dict[str, Any]]) -> float | None:
    """A fault to the first aborted attempt of its lane (any lane for the router) after it, by the
    loss the attempt names (a kill: the killed role's)."""
    lanes = None if fault["kind"] == "router" else {lane_namespace(BASE, fault["lane"])}
    found = [a["lost_at"] for a in aborted if a.get("lost_at") and a["lost_at"] >= fault["at"] - 0.01
             and (lanes is None or a.get("lane") in lanes)
             and (fault["kind"] != "kill" or a.get("missing") == fault["role"])]
    return round(min(found) - fault["at"], 3) if found else None


FAULT_KINDS = ("kill", "router", "partition")


def memory_figures(slopes: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The reference's memory slope per process (``memory_slopes``) and the worst of them."""
    per = {n: s["mb_per_100_trials"] for n, s in slopes.items()}
    return {"memory_slope_mb_per_100_trials": per,
            "memory_slope_worst": max((v for v in per.values() if v is not None), default=None)}


def by_kind(faults: list[dict[str, Any]], value: Callable[[dict[str, Any]], float | None]) -> dict[str, Any]:
    """The percentiles of ``value`` over the faults of each kind (those where it is not None)."""
    return {kind: percentiles([v for f in faults if f["kind"] == kind and (v := value(f)) is not None])
            for kind in FAULT_KINDS}


def reference_summary(out: Path, phases: dict[str, Any], lanes: int) -> dict[str, Any]:
    """The fault-free run alone (``--phases reference``): its trials and memory slopes."""
    finals = runs.final_records(out / "reference")
    slopes = memory_slopes(out / "reference" / "memory.jsonl")
    return {"benchmark": "soak-lanes", "lanes": lanes, "reference_trials": len(finals), **memory_figures(slopes),
            "memory": slopes, "phases": phases, "run_dir": str(out)}


def summary(out: Path, scenes: list[Path], phases: dict[str, Any], lanes: int) -> dict[str, Any]:
    if not (out / "faults" / runs.RESULTS).exists():
        return reference_summary(out, phases, lanes)
    names = [load_scene(p)["name"] for p in scenes]
    reference = {r["trial_id"]: r for r in runs.final_records(out / "reference")}
    records = runs.ResultsLog(out / "faults" / runs.RESULTS).records()
    finals = [r for r in records if r["termination"] != "aborted"]
    by_trial = Counter(r["trial_id"] for r in finals)
    aborted = runs.ResultsLog(out / "faults" / runs.ABORTED).records()
    wrong = {r["trial_id"]: d for r in finals if r["trial_id"] in reference
             and (d := differences(reference[r["trial_id"]], r))}
    path = out / "faults" / "faults.jsonl"
    faults = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    made = [f for f in faults if "skipped" not in f]
    return {
        "benchmark": "soak-lanes", "lanes": lanes, "trials": len(names),
        "records": sum(by_trial.values()), "lost": sum(1 for n in names if by_trial[n] != 1),
        "wrong": len(wrong), "wrong_trials": dict(list(wrong.items())[:10]),
        "unreferenced": sum(1 for n in names if n not in reference),
        "reruns": len({a["trial_id"] for a in aborted}), "aborted_attempts": len(aborted),
        "kills": len([f for f in made if f["kind"] == "kill"]),
        "kills_by_role": dict(Counter(f["role"] for f in made if f["kind"] == "kill")),
        "kills_skipped": len(faults) - len(made),
        "router_restarts": len([f for f in made if f["kind"] == "router"]),
        "partitions": len([f for f in made if f["kind"] == "partition"]),
        "detection_s": by_kind(made, lambda f: detection_s(f, aborted)),
        "gone_s": by_kind(made, lambda f: f.get("gone_s")), "recovery_s": by_kind(made, lambda f: f["recovery_s"]),
        "unrecovered": sum(1 for f in made if f["recovery_s"] is None),
        **memory_figures(memory_slopes(out / "reference" / "memory.jsonl")),
        "terminations": dict(Counter(r["termination"] for r in finals)),
        "phases": phases, "run_dir": str(out),
    }


def main(args: Any) -> int:
    if os.geteuid() != 0:
        raise SystemExit("the multi-lane soak makes network namespaces (ip netns): run it as root")
    out = args.out or REPO_ROOT / "runs" / "soak-lanes"
    scenes = make_scenes(out / "scenes", args.trials, args.seed)
    plan = fault_plan(args.trials, args.lanes, args.kills, args.router_restarts, args.partitions, args.seed)
    plan_path = out / "plan.json"
    if plan_path.exists() and json.loads(plan_path.read_text()) != plan:
        raise SystemExit(f"{plan_path} is another plan (other options): pass a new --out")
    plan_path.write_text(json.dumps(plan, indent=1))
    processes = Processes(args.lanes, args.ranker, out / "logs")
    phases: dict[str, Any] = {}
    with Network(args.lanes) as network:
        try:
            processes.start_router()
            processes.start_lanes()
            config = SessionConfig(connect=[f"tcp/127.0.0.1:{processes.port}"], namespace=BASE)
            with open_session(config) as session:
                deadline = time.monotonic() + 600
                while len(lanes_whole(session, args.lanes)) < args.lanes:
                    if time.monotonic() > deadline:
                        raise SystemExit(f"the lanes did not come up: see {out / 'logs'}")
                    time.sleep(1.0)
                for phase in args.phases:
                    faults = None if phase == "reference" else Faults(
                        plan, out / "faults" / "faults.jsonl", processes, network, session, args.partition_s)
                    if faults is not None:
                        (out / "faults").mkdir(parents=True, exist_ok=True)
                    phases[phase] = run_phase(out / phase, scenes, args.ranker, processes, faults)
        finally:
            processes.stop()
    print(json.dumps(summary(out, scenes, phases, args.lanes)), flush=True)
    return 0
