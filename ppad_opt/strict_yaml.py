"""The YAML dialect of the configs: strict loading and round-trip-safe dumping.

`load_yaml` is ``yaml.safe_load`` that also rejects a mapping key given twice (PyYAML keeps the
last one silently); `dump_yaml` double-quotes strings holding YAML line breaks (NEL, LS, PS),
which a plain scalar would turn into spaces on reading back. `ppad_opt.config` builds and
checks the dataclasses on top of these.
"""

from __future__ import annotations

from typing import Any

import yaml

__all__ = ["dump_yaml", "load_yaml"]

_MERGE_TAG = "tag:yaml.org,2002:merge"


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects a mapping key given twice."""


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: list[Any] = []
    for key_node, _ in node.value:
        if key_node.tag == _MERGE_TAG:
            continue
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"found duplicate key {key!r}",
                key_node.start_mark,
            )
        seen.append(key)
    return loader.construct_mapping(node, deep=True)


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_unique_mapping,
)


def load_yaml(text: str) -> Any:
    """Parse `text` (safe: no Python objects); yaml.YAMLError on bad YAML or a repeated key."""
    return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass: safe


class _Dumper(yaml.SafeDumper):
    """SafeDumper that double-quotes strings holding YAML line breaks (NEL, LS, PS), which a
    plain scalar would turn into spaces on reading back."""


def _str_representer(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    style = '"' if any(c in value for c in "\x85\u2028\u2029") else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_Dumper.add_representer(str, _str_representer)


def dump_yaml(data: Any) -> str:
    """`data` (plain dicts, lists, scalars) as YAML in insertion order, innermost lists inline."""
    return yaml.dump(
        data, Dumper=_Dumper, sort_keys=False, allow_unicode=True, default_flow_style=None
    )
