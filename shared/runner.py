"""One entry point for every service: ``run_service`` parses the shared flags, builds the service's
settings, starts it and serves the settings in use on ``NS/config/ROLE``.

Each service's settings are one frozen dataclass. Where a field's value comes from, last wins:
  1. the dataclass default;
  2. its documented environment alias (``SINGULATE_RANKER`` for the ranker's ``impl``, ...);
  3. ``--config FILE``, a YAML map of field names to values (unknown names are errors);
  4. the service's own flags (``--impl``, ``--width``, ...), where it has them.
A bad value anywhere is logged with where it came from, and the service exits with status 2.
"""

from __future__ import annotations

import argparse
import logging
import os
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Callable, Generic, Iterable, TypeVar

from shared.service import Service, setup_logging
from shared.session import SessionConfig, add_session_args, session_config_from_args
from shared.settings import overrides_from_yaml, settings_from_mapping

S = TypeVar("S")


@dataclass
class ServiceEntry(Generic[S]):
    """What a service declares: its role, settings type and how it is built from them."""

    role: str
    settings: type[S]
    build: Callable[[SessionConfig, S], Service]
    description: str = ""
    env: dict[str, str] = field(default_factory=dict)   # settings field -> environment alias
    flags: Callable[[argparse.ArgumentParser], None] | None = None   # the service's own flags (default None)
    before: Callable[[S], None] | None = None   # work after the settings parse, before the service is built


def settings_from_env(cls: type[S], env: dict[str, str], what: str) -> S:
    """``cls`` with the fields whose environment alias is set taken from it."""
    kinds = {f.name: type(getattr(cls(), f.name)) for f in fields(cls)}
    values: dict[str, Any] = {}
    for name, variable in env.items():
        raw = os.environ.get(variable)
        if raw is None or raw == "":
            continue
        try:
            values[name] = raw if kinds[name] is str else [float(v) for v in raw.split(",")] \
                if kinds[name] is tuple else kinds[name](raw)
        except ValueError:
            kind = "comma-separated numbers" if kinds[name] is tuple else kinds[name].__name__
            raise ValueError(f"{variable}={raw!r}: {what} setting {name} must be {kind}") from None
    return settings_from_mapping(cls, values, what)


def resolve_settings(entry: ServiceEntry[S], args: argparse.Namespace, flagged: Iterable[str] = ()) -> S:
    """The settings in use: defaults, then environment aliases, then ``--config``, then the flags
    named in ``flagged`` (the service's own) that were given."""
    settings = settings_from_env(entry.settings, entry.env, entry.role)
    if getattr(args, "config", None):
        settings = replace(settings, **overrides_from_yaml(entry.settings, args.config, entry.role))
    given = {name: getattr(args, name) for name in flagged if getattr(args, name, None) is not None}
    return replace(settings, **given) if given else settings


def build_parser(entry: ServiceEntry[S]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The service's parser (``--config``, its own flags, the session flags) and the settings
    fields its own flags set."""
    parser = argparse.ArgumentParser(prog=entry.role, description=entry.description)
    parser.add_argument("--config", help=f"YAML map of {entry.settings.__name__} fields to override")
    before = len(parser._actions)
    if entry.flags is not None:
        entry.flags(parser)
    flagged = [action.dest for action in parser._actions[before:]]
    add_session_args(parser)
    return parser, flagged


def run_service(entry: ServiceEntry[S], argv: list[str] | None = None) -> int:
    """Parse the flags, build the settings and the service, and serve until stopped."""
    parser, flagged = build_parser(entry)
    args = parser.parse_args(argv)
    setup_logging()
    log = logging.getLogger(entry.role)
    try:
        settings = resolve_settings(entry, args, flagged)
        if entry.before is not None:
            entry.before(settings)
        service = entry.build(session_config_from_args(args), settings)
    except (ValueError, OSError, RuntimeError) as exc:   # RuntimeError: e.g. unusable weights
        log.error("%s", exc)
        return 2
    service.serve_settings(asdict(settings))
    service.run()
    return 0
