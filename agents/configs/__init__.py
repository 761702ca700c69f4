"""The trainers' hyperparameter files and the one loader that reads them.

A file holds one entry per algorithm and env id::

    ppo:
      F1Lap-v0:
        base: ppo.yaml      # optional: that file's entry (a file beside this one) ...
        ent_coef: 0.005     # ... with these keys on top

A shipped model's file is named after it (``ppo_seed_sector.yaml`` made
``agents/pretrained/ppo_seed_sector.zip``, and the model's JSON record names the file). An
entry that differs from another in a few keys names that one as its ``base``; nested mappings
(``env_kwargs``) merge key by key, everything else is replaced.

The settings are dataclasses and their fields are the schema: :func:`build` checks every key
of an entry against the fields' types and the class's own ``check()``, and a
:class:`ConfigError` names the key and the file that set it (the override or its base).
Dataclasses rather than a validation library: the trainers' configurations are already
frozen dataclasses (:class:`agents.jaxrl.ppo.PPOConfig`, :class:`agents.jaxrl.sac.SACConfig`),
so one declaration is both what the trainer takes and what a file may say.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import yaml

ENV_ID = "F1Lap-v0"
ALGOS = ("ppo", "sac")
DIR = Path(__file__).resolve().parent


class ConfigError(ValueError):
    """A hyperparameter file that cannot be read, or an entry with a bad key; the message
    names the file and the key."""


@dataclasses.dataclass(frozen=True)
class Entry:
    """One resolved entry: its keys (bases merged in) and the file that set each key."""

    path: Path  # the file asked for
    algo: str
    env_id: str
    values: dict[str, Any]
    sources: dict[str, Path]  # key (nested: "env_kwargs.start") -> the file that set it

    def error(self, key: str | None, message: str) -> ConfigError:
        """A ConfigError ``FILE: ALGO / ENV_ID: message``, FILE being the one that set ``key``."""
        file = self.sources.get(key, self.path) if key else self.path
        return ConfigError(f"{file}: {self.algo} / {self.env_id}: {message}")

    def reject_unknown(self, known, section: str | None = None) -> None:
        """A ConfigError naming the keys (of ``section``, a nested mapping) outside ``known``."""
        values = self.values if section is None else self.values[section]
        unknown = sorted(set(map(str, values)) - set(known))
        if unknown:
            key = unknown[0] if section is None else f"{section}.{unknown[0]}"
            where = "" if section is None else f" in {section}"
            raise self.error(
                key,
                f"unknown key(s) {', '.join(unknown)}{where} (known: {', '.join(sorted(known))})",
            )


def read(path: Path, algo: str, env_id: str = ENV_ID) -> Entry:
    """The entry ``algo`` -> ``env_id`` of the YAML file ``path``, its ``base`` files merged
    in (see the module docstring)."""
    values, sources = _resolve(Path(path), algo, env_id, ())
    return Entry(Path(path), algo, env_id, values, sources)


def _resolve(path: Path, algo: str, env_id: str, seen: tuple) -> tuple[dict, dict]:
    doc = _yaml(path)
    unknown = sorted(set(map(str, doc)) - set(ALGOS))
    if unknown:
        raise ConfigError(
            f"{path}: unknown algorithm key(s) {', '.join(unknown)}; known: {', '.join(ALGOS)}"
        )
    entry = doc.get(algo, {}).get(env_id) if isinstance(doc.get(algo), dict) else None
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: no '{algo}: {env_id}:' entry (a mapping of settings)")
    entry = dict(entry)
    base = entry.pop("base", None)
    own = _sources(entry, path)
    if base is None:
        return entry, own
    if not isinstance(base, str) or path.name in seen or base == path.name:
        raise ConfigError(f"{path}: base = {base!r}: a YAML file beside it, without cycles")
    # Beside the file, else a shipped config (a copy of ppo_finetune.yaml still finds ppo.yaml).
    found = next((d / base for d in (path.parent, DIR) if (d / base).is_file()), None)
    if found is None:
        raise ConfigError(f"{path}: base = {base!r}: no such file beside it or in {DIR}")
    values, sources = _resolve(found, algo, env_id, (*seen, path.name))
    return _merge(values, entry), {**sources, **own}


def _yaml(path: Path) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read hyperparameter file {path}: {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML{at}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping of algorithm -> env id -> settings")
    return doc


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        both = isinstance(value, dict) and isinstance(base.get(key), dict)
        out[key] = _merge(base[key], value) if both else value
    return out


def _sources(entry: dict, path: Path, prefix: str = "") -> dict[str, Path]:
    out = {}
    for key, value in entry.items():
        out[prefix + str(key)] = path
        if isinstance(value, dict):
            out.update(_sources(value, path, f"{prefix}{key}."))
    return out


# --- Checking an entry against a dataclass -------------------------------------------------


def field_names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def build(cls, entry: Entry, section: str | None = None):
    """``cls`` (a dataclass) from the entry's keys that are its fields (or from the nested
    mapping ``section``), each value checked against the field's type (lists become tuples;
    a field whose type is a dataclass is built from its own mapping), then ``cls.check()``
    when it has one. Errors name the key and its file."""
    values = entry.values if section is None else entry.values[section]
    prefix = "" if section is None else f"{section}."
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise entry.error(section, f"{section or 'the entry'} needs '{f.name}'")
            continue
        key = prefix + f.name
        nested = _dataclass_of(hints[f.name])
        if nested is not None and values[f.name] is not None:
            if not isinstance(values[f.name], dict):
                raise entry.error(key, f"{key.replace('.', ' ')} must be a mapping")
            entry.reject_unknown(field_names(nested), key)
            kwargs[f.name] = build(nested, entry, key)
            continue
        try:
            kwargs[f.name] = _typed(values[f.name], hints[f.name])
        except TypeError as exc:
            raise entry.error(key, f"{_label(key)} = {values[f.name]!r}: must be {exc}") from None
    obj = cls(**kwargs)
    if hasattr(obj, "check"):
        try:
            obj.check()
        except ValueError as exc:  # the message starts with the field's name
            name = str(exc).split(" ", 1)[0]
            label = f"{section.replace('.', ' ')} {exc}" if section else str(exc)
            raise entry.error(prefix + name, label) from None
    return obj


def _label(key: str) -> str:
    return key.replace(".", " ")


def _dataclass_of(hint):
    for t in (hint, *typing.get_args(hint)):
        if dataclasses.is_dataclass(t):
            return t
    return None


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _typed(value, hint):
    """``value`` as the type ``hint`` takes it (a list as a tuple), or TypeError saying what
    the type is. Numbers are not converted, so a record of the run shows the file's values."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _typed(value, inner)
    if hint is Any:
        return value
    if origin is tuple or hint is tuple:
        if not isinstance(value, (list, tuple)):
            raise TypeError("a list")
        each = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        if each is None and args and len(args) != len(value):
            raise TypeError(f"a list of {len(args)}")
        kinds = [each] * len(value) if each is not None else (args or [Any] * len(value))
        return tuple(_typed(v, k) for v, k in zip(value, kinds))
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise TypeError("a mapping")
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise TypeError("true or false")
        return value
    if hint is int:
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise TypeError("an integer")
        return value
    if hint is float:
        if not _number(value):
            raise TypeError("a number (a YAML float has a dot: 3.0e-4)")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise TypeError("text")
        return value
    return value


# --- The JAX trainers' files ---------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TrainTracks:
    """``train_tracks:``: train on procedural circuits (one per env) instead of ``--track``."""

    random: int  # number of procedural circuits (f1_env.track.builtin.random_track)
    first_seed: int = 1_000_000  # seed of the first of them
    n_points: int = 7001  # grid points of each (one size for all)
    widths: str = "uniform"  # uniform (one half width a lap) or varying (per side, along it)

    def check(self) -> None:
        from f1_env.track.procedural import WIDTH_STYLES

        if self.widths not in WIDTH_STYLES:
            raise ValueError(f"widths = {self.widths!r}: one of {', '.join(WIDTH_STYLES)}")
        for key, low in (("random", 1), ("first_seed", 0), ("n_points", 1000)):
            if getattr(self, key) < low:
                raise ValueError(f"{key} = {getattr(self, key)!r}: must be an integer >= {low}")


@dataclasses.dataclass(frozen=True)
class JaxRun:
    """The keys of a JAX trainer's entry that configure the run, not the algorithm."""

    n_timesteps: int = 10_000_000  # default budget [env steps] per seed
    # keywords of f1_env.envs.core.make_params for the training envs (evaluation always uses
    # the standard start with randomize_start)
    env_kwargs: dict = dataclasses.field(default_factory=dict)
    train_tracks: TrainTracks | None = None


def load_jax(path: Path, config_cls, algo: str, env_id: str = ENV_ID):
    """``(config, env_kwargs, n_timesteps)`` of a JAX trainer's entry: ``config`` a
    ``config_cls`` (:class:`agents.jaxrl.ppo.PPOConfig` or :class:`agents.jaxrl.sac.SACConfig`);
    ``env_kwargs`` holds ``train_tracks`` (a dict) when the entry has it."""
    entry = read(path, algo, env_id)
    if "train_tracks" in entry.values and not isinstance(entry.values["train_tracks"], dict):
        raise entry.error(
            "train_tracks",
            "train_tracks needs 'random: N' (and optionally first_seed, n_points, widths)",
        )
    entry.reject_unknown(field_names(config_cls) | field_names(JaxRun))
    run = build(JaxRun, entry)
    cfg = build(config_cls, entry)
    env_kwargs = dict(run.env_kwargs)
    if run.train_tracks is not None:
        env_kwargs["train_tracks"] = dataclasses.asdict(run.train_tracks)
    return cfg, env_kwargs, run.n_timesteps


# Run records from before the action interfaces named them by their action map ("driver").
_OLD_DRIVERS = {"none": "controls", "qss": "qss_commands"}


def from_record(config_cls, hyperparams: dict):
    """A trainer's configuration from the ``hyperparams`` a run recorded (``run.json``, a
    checkpoint's metadata)."""
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in hyperparams.items()}
    if "driver" in kw:
        driver = kw.pop("driver")
        kw["interface"] = _OLD_DRIVERS.get(driver, driver)
    return config_cls(**kw)
