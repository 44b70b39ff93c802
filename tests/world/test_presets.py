"""configs/world/*.yaml mirror the presets field by field."""

from pathlib import Path

import pytest

from ppad_opt.config import load_config
from ppad_opt.world.presets import PRESETS, preset
from ppad_opt.world.world_config import WorldConfig

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "world"


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_yaml_mirrors_preset(name: str):
    assert load_config(CONFIGS / f"{name}.yaml", WorldConfig) == PRESETS[name]


def test_every_world_yaml_is_a_preset():
    assert {p.stem for p in CONFIGS.glob("*.yaml")} == set(PRESETS)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match="bench, demo, tiny, train40"):
        preset("huge")


def test_demo_preset_has_about_ten_train_and_four_val_scenes():
    demo = PRESETS["demo"]
    assert (demo.num_train_scenes, demo.num_val_scenes) == (10, 4)
    assert demo.version == "v1.0-trainval" and demo.scene_duration_s == 20.0
