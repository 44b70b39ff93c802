"""Frozen-dataclass configs mirrored by YAML files; unknown keys are errors.

Component configs are ``@dataclass(frozen=True)`` trees defined next to their components; this
module only builds, overrides, dumps and hashes them. Values are checked against the field
annotations (resolved with ``typing.get_type_hints``) with light coercion:

- ``float`` accepts ints and numeric strings such as ``1e-3`` (YAML 1.1 reads that as a string);
  ``int``, ``str`` and ``bool`` are strict (``bool`` rejects 1 and "yes").
- ``Literal[...]`` must be one of its choices; ``enum.Enum`` subclasses are given by member name.
- ``tuple[X, ...]``, ``tuple[X, Y]`` and ``list[X]`` come from YAML lists, ``dict[str, X]`` and
  nested dataclasses from mappings; ``X | None`` accepts null; ``pathlib.Path`` accepts strings.

Every error is a ConfigError naming the dotted key path (``world.traffic.idm_headway_s``) and the
source (file name or "command line"). YAML mappings with a repeated key are rejected too.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import hashlib
import json
import re
import types
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePath
from typing import Any, Literal, TypeVar, Union, cast, get_args, get_origin, get_type_hints

import yaml

from ppad_opt.atomic import atomic_write_text
from ppad_opt.strict_yaml import dump_yaml, load_yaml

__all__ = [
    "ConfigError",
    "apply_overrides",
    "config_hash",
    "dump_config",
    "from_dict",
    "load_config",
    "to_dict",
]

T = TypeVar("T")

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


class ConfigError(ValueError):
    """A config file, mapping or override that does not match its dataclass tree."""


# --------------------------------------------------------------------------- YAML


def _load_yaml(text: str, source: str) -> Any:
    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from exc


# --------------------------------------------------------------------------- building


def _join(path: str, key: object) -> str:
    return f"{path}.{key}" if path else str(key)


def _where(path: str) -> str:
    return f"'{path}'" if path else "the top level"


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "None"
    if isinstance(tp, type) and get_origin(tp) is None:
        return tp.__name__
    return str(tp).replace("typing.", "")


def _mismatch(tp: Any, value: Any, path: str, source: str, expected: str = "") -> ConfigError:
    return ConfigError(
        f"{source}: {_where(path)} expects {expected or _type_name(tp)}, "
        f"got {value!r} ({type(value).__name__})"
    )


_FIELD_TYPES: dict[type, dict[str, Any]] = {}


def _field_types(cls: type) -> dict[str, Any]:
    """Resolved annotations of the ``init`` fields of dataclass ``cls``, in field order."""
    if cls not in _FIELD_TYPES:
        hints = get_type_hints(cls)
        fields = dataclasses.fields(cast(Any, cls))
        _FIELD_TYPES[cls] = {f.name: hints[f.name] for f in fields if f.init}
    return _FIELD_TYPES[cls]


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _unknown_key(cls: type, key: object, path: str, source: str) -> ConfigError:
    allowed = list(_field_types(cls))
    hint = difflib.get_close_matches(str(key), allowed, n=1)
    did_you_mean = f" (did you mean '{hint[0]}'?)" if hint else ""
    return ConfigError(
        f"{source}: unknown key '{_join(path, key)}'{did_you_mean}; "
        f"allowed keys of {cls.__name__}: {', '.join(allowed)}"
    )


def _construct(cls: type[T], kwargs: dict[str, Any], path: str, source: str) -> T:
    """``cls(**kwargs)`` with ValueErrors from ``__post_init__`` turned into ConfigErrors."""
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{source}: invalid {cls.__name__} at {_where(path)}: {exc}") from exc


def _build(cls: type[T], data: Any, path: str, source: str) -> T:
    if not isinstance(data, Mapping):
        raise _mismatch(cls, data, path, source, f"a mapping of {cls.__name__} fields")
    types_ = _field_types(cls)
    for key in data:
        if key not in types_:
            raise _unknown_key(cls, key, path, source)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cast(Any, cls)):
        if not f.init:
            continue
        if f.name in data:
            kwargs[f.name] = _coerce(types_[f.name], data[f.name], _join(path, f.name), source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(
                f"{source}: missing required key '{_join(path, f.name)}' ({cls.__name__})"
            )
    return _construct(cls, kwargs, path, source)


def _coerce(tp: Any, value: Any, path: str, source: str) -> Any:
    """``value`` checked (and lightly converted) against the annotation ``tp``."""
    if tp is Any or tp is object:
        return value
    origin, args = get_origin(tp), get_args(tp)
    if tp in (tuple, list, dict):
        origin, args = tp, ((Any, ...) if tp is tuple else ())
    if origin is Union or origin is types.UnionType:
        return _coerce_union(tp, args, value, path, source)
    if origin is Literal:
        for choice in args:
            if value == choice and type(value) is type(choice):
                return choice
        choices = ", ".join(repr(c) for c in args)
        raise _mismatch(tp, value, path, source, f"one of {choices}")
    if origin is tuple:
        return _coerce_tuple(tp, args, value, path, source)
    if origin in (list, Sequence):
        if isinstance(value, str) or not isinstance(value, list | tuple):
            raise _mismatch(tp, value, path, source, f"a list ({_type_name(tp)})")
        item = args[0] if args else Any
        items = [_coerce(item, v, f"{path}[{i}]", source) for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if origin in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise _mismatch(tp, value, path, source, f"a mapping ({_type_name(tp)})")
        kt, vt = args if args else (Any, Any)
        return {
            _coerce(kt, k, _join(path, k), source): _coerce(vt, v, _join(path, k), source)
            for k, v in value.items()
        }
    if origin is not None or not isinstance(tp, type):
        raise TypeError(f"config annotation {tp!r} at {_where(path)} is not supported")
    return _coerce_class(tp, value, path, source)


def _coerce_union(tp: Any, args: tuple[Any, ...], value: Any, path: str, source: str) -> Any:
    if value is None:
        if type(None) in args:
            return None
        raise _mismatch(tp, value, path, source)
    options = [a for a in args if a is not type(None)]
    if len(options) == 1:
        option = options[0]
        if option in (bool, int, float, str):  # say "int | None", not just "int"
            try:
                return _coerce(option, value, path, source)
            except ConfigError:
                raise _mismatch(tp, value, path, source) from None
        return _coerce(option, value, path, source)
    options.sort(key=lambda a: a is not type(value))  # an exact type match wins (int | float)
    reasons = []
    for option in options:
        try:
            return _coerce(option, value, path, source)
        except ConfigError as exc:
            reasons.append(str(exc))
    raise ConfigError(f"{_mismatch(tp, value, path, source)} [{'; '.join(reasons)}]")


def _coerce_tuple(tp: Any, args: tuple[Any, ...], value: Any, path: str, source: str) -> Any:
    if isinstance(value, str) or not isinstance(value, list | tuple):
        raise _mismatch(tp, value, path, source, f"a list ({_type_name(tp)})")
    if len(args) == 2 and args[1] is Ellipsis:
        kinds = [args[0]] * len(value)
    elif args == ((),):  # tuple[()]
        kinds = []
    else:
        kinds = list(args)
    if len(kinds) != len(value):
        raise _mismatch(tp, value, path, source, f"{len(kinds)} items ({_type_name(tp)})")
    return tuple(
        _coerce(k, v, f"{path}[{i}]", source)
        for i, (k, v) in enumerate(zip(kinds, value, strict=True))
    )


def _coerce_class(tp: type, value: Any, path: str, source: str) -> Any:
    if dataclasses.is_dataclass(tp):
        return value if isinstance(value, tp) else _build(tp, value, path, source)
    if issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        if isinstance(value, str) and value in tp.__members__:
            return tp[value]
        names = ", ".join(tp.__members__)
        raise _mismatch(tp, value, path, source, f"a {tp.__name__} member name, one of {names}")
    ok = False
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
            return float(value)
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif issubclass(tp, PurePath):
        if isinstance(value, str | PurePath):
            return tp(value)
    else:
        ok = isinstance(value, tp)
    if ok:
        return value
    raise _mismatch(tp, value, path, source)


def from_dict(cls: type[T], data: Mapping[str, Any], source: str = "<dict>") -> T:
    """Build the dataclass tree ``cls`` from a (YAML-loaded) mapping.

    Missing keys take the field defaults; unknown keys, missing required keys, wrong types and
    ValueErrors raised by ``__post_init__`` raise ConfigError naming the dotted key and
    ``source``.
    """
    if not _is_dataclass_type(cls):
        raise TypeError(f"{cls!r} is not a dataclass type")
    return _build(cls, data, "", source)


# --------------------------------------------------------------------------- overrides


def _merge(tree: dict[str, Any], parts: list[str], value: Any, source: str) -> None:
    """Set dotted ``parts`` of the plain mapping ``tree`` to ``value``; a mapping value merges
    into a mapping key by key, and a null section on the way becomes an empty one."""
    node = tree
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            key = ".".join(parts[: i + 1])
            raise ConfigError(
                f"{source}: cannot set '{'.'.join(parts)}': '{key}' is "
                f"{type(child).__name__}, not a config section"
            )
        node = child
    last = parts[-1]
    if isinstance(value, Mapping) and isinstance(node.get(last), dict):
        for k, v in value.items():
            _merge(node[last], [str(k)], v, source)
    else:
        node[last] = value


def apply_overrides(cfg: T, overrides: Sequence[str], source: str = "command line") -> T:
    """Copy of ``cfg`` with each ``dotted.key=value`` override applied in order.

    Values are YAML (``a.b=3``, ``a.c=[1,2]``, ``a.d=null``, ``a.e=true``, ``a.f=FAST``) and are
    validated like file values; a mapping value for a nested section merges key by key, and
    ``a.weights.k=1`` sets one entry of a ``dict[str, X]`` field. All overrides are applied
    before the tree is validated, so fields that must agree (two widths) can change together.
    """
    if isinstance(overrides, str):
        raise TypeError("overrides must be a sequence of 'key=value' strings, not one string")
    if not overrides:
        return cfg
    tree = to_dict(cfg)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"{source}: override {item!r} is not of the form dotted.key=value")
        value = _load_yaml(text, f"{source}: override {item!r}")
        _merge(tree, key.split("."), value, source)
    return from_dict(type(cfg), tree, source)


# --------------------------------------------------------------------------- files, hashing


def load_config(path: str | Path, cls: type[T], overrides: Sequence[str] = ()) -> T:
    """Read the YAML file ``path`` into dataclass ``cls``, then apply ``overrides``."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {file}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {file}: {exc}") from exc
    data = _load_yaml(text, str(file))
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{file}: the top level must be a mapping of {cls.__name__} fields, "
            f"got {type(data).__name__}"
        )
    return apply_overrides(from_dict(cls, data, source=str(file)), overrides)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_dict(value)
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {_plain(k): _plain(v) for k, v in value.items()}
    if isinstance(value, PurePath):
        return str(value)
    return value


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain YAML/JSON-ready dict of a dataclass tree: enums by name, tuples as lists."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"to_dict expects a dataclass instance, got {type(cfg).__name__}")
    return {f.name: _plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg) if f.init}


def config_hash(cfg: Any) -> str:
    """12 hex digits of the sha256 of the canonical (sorted, compact) JSON of ``to_dict(cfg)``."""
    canonical = json.dumps(to_dict(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:12]


def dump_config(cfg: Any, path: str | Path) -> Path:
    """Write ``cfg`` as YAML atomically; ``load_config(path, type(cfg)) == cfg``. Returns path."""
    header = f"# {type(cfg).__qualname__}, config_hash {config_hash(cfg)}\n"
    return atomic_write_text(path, header + dump_yaml(to_dict(cfg)))
