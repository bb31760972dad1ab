"""Run configs as JSON (config.json in every run folder) and the one rule for resuming.

Configs are frozen dataclasses, nested; ``to_json`` and ``from_json`` round-trip any of them by
their type hints (paths, tuples and nested configs included). An unknown or missing key is a
`ConfigError` naming it, so a damaged config.json is reported, not half-loaded.

The allowed range of every number is in `ranges` (checked before a program writes anything and
again when a saved config is loaded).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import types
import typing


from jaxhrl.runs.ranges import ConfigError, check_ranges


def to_json(cfg) -> dict:
    """A JSON-ready dict of a (nested) config dataclass: paths as strings, tuples as lists."""

    def convert(value):
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, pathlib.PurePath):
            return str(value)
        if isinstance(value, (tuple, list)):
            return [convert(v) for v in value]
        return value

    return convert(cfg)


def _kind(value) -> str:
    return "null" if value is None else f"{type(value).__name__} {json.dumps(value)[:40]}"


def _build(tp, value, where: str):
    """``value`` (parsed JSON) as the type hint ``tp`` says, checked as the command line checks
    it: a wrong type is a ConfigError naming the key, not a failure deep inside the run."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        tp = next(t for t in options if t is not type(None))
        origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_json(tp, value, where)
    if origin is typing.Literal:
        if value not in typing.get_args(tp) or isinstance(value, bool) != any(isinstance(a, bool) for a in typing.get_args(tp)):
            raise ConfigError(f"{where}: expected one of {', '.join(map(str, typing.get_args(tp)))}, got {_kind(value)}")
        return value
    if tp is pathlib.Path:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a path (a string), got {_kind(value)}")
        return pathlib.Path(value)
    if origin is tuple or tp is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {_kind(value)}")
        items = typing.get_args(tp)
        if len(items) == 2 and items[1] is Ellipsis:
            return tuple(_build(items[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if items and len(items) != len(value):
            raise ConfigError(f"{where}: expected {len(items)} items, got {len(value)}")
        return tuple(_build(t, v, f"{where}[{i}]") for i, (t, v) in enumerate(zip(items, value))) if items else tuple(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_kind(value)}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_kind(value)}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {_kind(value)}")
        return float(value)
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_kind(value)}")
    return value


def from_json(cls, data: dict, where: str = "config"):
    """``cls`` built from ``to_json``'s output; raises ConfigError on any mismatch."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected an object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}")
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _build(hints[name], data[name], f"{where}.{name}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from None


def save(cfg, run_dir) -> None:
    """Write ``<run_dir>/config.json`` atomically (a kill leaves the old file or the new one)."""
    path = pathlib.Path(run_dir) / "config.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(to_json(cfg), indent=2) + "\n")
    tmp.replace(path)


def load_json(run_dir) -> dict:
    """``<run_dir>/config.json`` as a dict; ConfigError (naming the file) if it is unreadable."""
    path = pathlib.Path(run_dir) / "config.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path}: unreadable ({type(err).__name__})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a JSON object")
    return data


def load(cls, run_dir):
    """The config saved in ``<run_dir>/config.json``; ConfigError (naming the file) if it is damaged."""
    path = pathlib.Path(run_dir) / "config.json"
    try:
        data = with_keys_removed(cls, with_keys_added(cls, load_json(run_dir)))
        cfg = from_json(cls, data)
        check_ranges(cfg, prefix="", sep="_")
        return cfg
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def with_keys_added(cls, data):
    """``data`` with ``cls.KEYS_ADDED`` (dotted key -> value; optional) filled in where absent:
    the values that options added after a run was saved had for it."""
    for dotted, value in getattr(cls, "KEYS_ADDED", {}).items():
        *parents, key = dotted.split(".")
        node = data
        for name in parents:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict) and key not in node:
            node[key] = value
    return data


def with_keys_removed(cls, data):
    """``data`` without ``cls.KEYS_REMOVED`` (dotted key -> the value every run had; optional):
    options that are gone, whose one value is now how the code always behaves. A run saved with
    another value cannot be repeated by this code: ConfigError."""
    for dotted, value in getattr(cls, "KEYS_REMOVED", {}).items():
        *parents, key = dotted.split(".")
        node = data
        for name in parents:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict) and key in node:
            if node[key] != value:
                raise ConfigError(f"{key} is {node[key]!r}: that option is gone (only {value!r} is left)")
            del node[key]
    return data


# What a --resume takes from its command line. The budget, the progress bar and the run folder's
# place, and how the teacher is reached (server, key variable, timeouts, retries): a moved or
# slow server must not keep a resumed run calling the old one. Everything else changes results
# and is the saved run's.
RESUME_KEEPS_NEW = ("run_dir", "frames", "resume", "progress")
CONNECTION = ("llm.base_url", "llm.api_key_env", "llm.timeout", "llm.retries", "llm.backoff", "llm.max_delay",
              "llm.breaker_failures", "llm.breaker_cooldown")


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING  # required: any value is given


def _given(new, saved, prefix=""):
    """(dotted name, new value, saved value) of each setting of ``new`` given on the command
    line (not its default) that differs from ``saved``."""
    for f in dataclasses.fields(new):
        name, value, old = prefix + f.name, getattr(new, f.name), getattr(saved, f.name)
        if dataclasses.is_dataclass(value):
            yield from _given(value, old, name + ".")
            continue
        default = _default(f)
        if value != old and (default is dataclasses.MISSING or value != default):
            yield name, value, old


def _replace_dotted(cfg, dotted: str, value):
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _replace_dotted(getattr(cfg, head), rest, value)})


def option(dotted: str) -> str:
    return "--" + dotted.replace("_", "-")


def resumed(cfg, run_dir):
    """(config, notes): the config a ``--resume`` runs with, the saved one, except what
    `RESUME_KEEPS_NEW` and `CONNECTION` name, which the command line sets (a note says which
    connection settings it changed). Any other setting given that differs from the saved run is a
    ConfigError: a resumed run cannot change its results."""
    old = load(type(cfg), run_dir)
    notes = []
    for name, value, saved in _given(cfg, old):
        if name in RESUME_KEEPS_NEW:
            continue
        if name not in CONNECTION:
            raise ConfigError(f"{option(name)} {value} differs from the resumed run's {saved}: a resumed run "
                              "keeps the settings that change its results (start a new run folder to change it)")
        old = _replace_dotted(old, name, value)
        notes.append(f"{option(name)} given with --resume replaces the saved run's")
    cfg = dataclasses.replace(old, run_dir=pathlib.Path(run_dir), frames=cfg.frames, resume=True,
                              progress=cfg.progress)
    return cfg, notes
