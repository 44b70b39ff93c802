"""Scene names that put generated scenes into the devkit's official splits.

The devkit assigns scenes to splits by name (`nuscenes.utils.splits.create_splits_scenes`), and
converters filter by those splits, so a generated train scene must carry a name from the
official train list. Names are drawn in list order, skipping ids the CAN-bus API treats as
defective in the real data (it raises for the first group, warns for the others).
"""

from nuscenes.utils.splits import create_splits_scenes

__all__ = ["CAN_BLACKLIST", "CAN_WARNING_IDS", "SPLITS_BY_VERSION", "pick_scene_names"]

# nuscenes-devkit 1.2.0 `NuScenesCanBus.can_blacklist`: get_messages raises "no CAN bus data".
CAN_BLACKLIST: frozenset[int] = frozenset([*range(161, 169), *range(170, 177), *range(309, 315)])

# `NuScenesCanBus.route_blacklist` (default max_misalignment) and the scene without
# vehicle_monitor messages: get_messages only warns, but the warnings would be false for us.
CAN_WARNING_IDS: frozenset[int] = frozenset(
    [
        71, 73, 74, 75, 76, 85, 100, 101, 106, 107, 108, 109, 110, 112, 113, 114, 115, 116, 117,
        118, 119, 261, 262, 263, 264, 276, 302, 303, 304, 305, 306, 334, 388, 389, 390, 436, 499,
        500, 501, 502, 504, 505, 506, 507, 508, 509, 510, 511, 512, 513, 514, 515, 517, 518, 547,
        548, 549, 550, 551, 556, 557, 558, 559, 560, 561, 562, 563, 564, 565, 730, 731, 733, 734,
        735, 736, 737, 738, 778, 780, 781, 782, 783, 784, 904, 905, 1073, 1074, 419,
    ]
)  # fmt: skip

# version -> (train split, val split) of `create_splits_scenes()`
SPLITS_BY_VERSION: dict[str, tuple[str, str]] = {
    "v1.0-trainval": ("train", "val"),
    "v1.0-mini": ("mini_train", "mini_val"),
}


def _usable(names: list[str]) -> list[str]:
    skip = CAN_BLACKLIST | CAN_WARNING_IDS
    return [n for n in names if int(n[-4:]) not in skip]


def pick_scene_names(version: str, num_train: int, num_val: int) -> tuple[list[str], list[str]]:
    """The first `num_train` / `num_val` usable names of the version's train / val split.

    version: 'v1.0-trainval' (splits train / val) or 'v1.0-mini' (mini_train / mini_val).
    Raises ValueError for an unknown version, negative counts, or more scenes than the split
    has usable names (v1.0-mini: 8 train, 2 val).
    """
    if version not in SPLITS_BY_VERSION:
        raise ValueError(f"version: expected one of {sorted(SPLITS_BY_VERSION)}, got {version!r}")
    if num_train < 0 or num_val < 0:
        raise ValueError(f"scene counts must be >= 0, got num_train={num_train}, num_val={num_val}")
    splits = create_splits_scenes()
    picked: list[list[str]] = []
    for split, count in zip(SPLITS_BY_VERSION[version], (num_train, num_val), strict=True):
        usable = _usable(splits[split])
        if count > len(usable):
            raise ValueError(
                f"{version}: asked for {count} scenes of split {split!r}, "
                f"but it has only {len(usable)} usable scene names"
            )
        picked.append(usable[:count])
    return picked[0], picked[1]
