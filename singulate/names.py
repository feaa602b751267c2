"""The names the commands take (rankers, weights, experiments), listed and checked before
anything starts: a wrong name is one line and exit 2, never a stack that fails to start."""

from __future__ import annotations

from pathlib import Path

from shared.experiments import EXPERIMENTS
from singulate.launcher import PRIVILEGED_RANKERS

ABOUT = {"cnn": "the Push-CNN, learned (the default; its weights: `singulate list weights`)",
         "baseline": "the paper's \"free space + tracking\"",
         "random": "uniform scores, seeded: the floor every method should beat",
         "oracle": "privileged: ranks by each push's outcome in ground truth (one push ahead)",
         "oracle2": "privileged: looks two pushes ahead in ground truth (about half a minute a frame)"}


def rankers() -> dict[str, str]:
    """Every ranker a private stack can start, with a line on each."""
    from services.ranker.rankers import RANKERS

    out = {name: ABOUT.get(name) or (cls.__doc__ or "").strip().split("\n")[0] for name, cls in sorted(RANKERS.items())}
    return out | {name: ABOUT.get(name, "privileged") for name in sorted(PRIVILEGED_RANKERS)}


def weights() -> dict[str, str]:
    """The shipped weights, by name, each with what its manifest says it is (the default first)."""
    import json

    from shared.push_cnn.network import DEFAULT_WEIGHTS, NAMED_WEIGHTS, WEIGHTS_DIR

    out = {}
    for name in sorted(NAMED_WEIGHTS, key=lambda n: (n != DEFAULT_WEIGHTS, n)):
        manifest = WEIGHTS_DIR / f"{name}.json"
        try:
            doc = json.loads(manifest.read_text())
            what = f"{doc.get('architecture', '?')}, {doc.get('dataset', {}).get('interactions', '?')} labels"
        except (OSError, ValueError):
            what = "manifest missing"
        out[name] = ("the default; " if name == DEFAULT_WEIGHTS else "") + what
    return out


def experiments() -> dict[int, str]:
    return {n: f"scenes/{e.name}/: {e.scenes} scenes of {e.objects} objects ({e.family})"
            for n, e in sorted(EXPERIMENTS.items())}


def check_ranker(ranker: str, weights_name: str | None) -> None:
    """A ranker this checkout can start, and weights only for the one that takes them; raises
    ValueError naming the valid choices."""
    known = rankers()
    if ranker not in known:
        raise ValueError(f"unknown ranker {ranker!r}: choose one of {', '.join(known)} (`singulate list rankers`), "
                         "or start your own ranker in a stack first and join it")
    if weights_name is None:
        return
    if ranker != "cnn":
        raise ValueError(f"--weights is for --ranker cnn, not {ranker!r}")
    check_weights(weights_name)


def check_weights(name: str) -> None:
    """A shipped name, or a .pt file that loads against its manifest (a file given by path is
    loaded here, so a broken one is one line before any stack starts, not a ranker that dies)."""
    from shared.push_cnn.network import NAMED_WEIGHTS, WeightsError, load_network, resolve_weights

    if name in NAMED_WEIGHTS:
        return
    if not (Path(name).suffix == ".pt" and resolve_weights(name).is_file()):
        raise ValueError(f"unknown weights {name!r}: a .pt file, or one of {', '.join(NAMED_WEIGHTS)} "
                         "(`singulate list weights`)")
    try:
        load_network(name)
    except WeightsError as exc:
        raise ValueError(f"--weights {exc}") from None


def check_out(out: str | Path | None, what: str = "--out") -> None:
    """A run directory to make or resume: not a file."""
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"{what} {out} is a file, not a run directory")
