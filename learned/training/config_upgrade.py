"""Read configs stored by earlier versions: fields added since take the value that rebuilds
the network those versions trained.

`from_dict` gives a missing key its field default, which is right for a YAML (the default is
the recommended setting) and wrong for a checkpoint whose config predates the field when the
default changes the architecture: the new default would build layers the stored weights do
not have. `upgrade_stored_config` fills each such field, only where it is absent, with its
value before it existed. Keys are dotted paths of the `TrainConfig` tree.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

__all__ = ["ADDED_FIELDS", "upgrade_stored_config"]

log = logging.getLogger(__name__)

# (dotted key, value that reproduces the network before the field existed)
ADDED_FIELDS: tuple[tuple[str, Any], ...] = (
    # agent-agent self-attention in the iterative prediction processes (issue 18, gap 1)
    ("model.ppad.prediction_planning.interactions.agent_agent", False),
)


def upgrade_stored_config(tree: Mapping[str, Any], source: str) -> dict[str, Any]:
    """A copy of a stored `to_dict(TrainConfig)` tree with every absent `ADDED_FIELDS` key set
    to its earlier value, where the section holding it is present (logged once per key)."""
    out = _copy(tree)
    for dotted, value in ADDED_FIELDS:
        *parents, leaf = dotted.split(".")
        node: Any = out
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
            if node is None:
                break
        if isinstance(node, dict) and leaf not in node:
            node[leaf] = value
            log.info("%s: config predates '%s'; reading it as %r", source, dotted, value)
    return out


def _copy(tree: Any) -> Any:
    if isinstance(tree, Mapping):
        return {k: _copy(v) for k, v in tree.items()}
    return tree
