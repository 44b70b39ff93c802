"""configs/data/*.yaml mirror their dataclasses field by field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from ppad_opt.config import ConfigError, load_config
from ppad_opt.data.convert_config import ConvertConfig
from ppad_opt.data.data_config import DataConfig

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "data"


def keys_of(path: Path) -> set[str]:
    import yaml

    return set(yaml.safe_load(path.read_text()))


def test_convert_yaml_is_the_default_config() -> None:
    path = CONFIGS / "convert.yaml"
    assert load_config(path, ConvertConfig) == ConvertConfig()
    assert keys_of(path) == {f.name for f in dataclasses.fields(ConvertConfig)}


def test_camera_yaml_is_the_default_data_config() -> None:
    path = CONFIGS / "camera.yaml"
    assert load_config(path, DataConfig) == DataConfig()
    assert keys_of(path) == {f.name for f in dataclasses.fields(DataConfig)}


def test_tiny_yaml_loads_and_names_every_field() -> None:
    path = CONFIGS / "tiny.yaml"
    cfg = load_config(path, DataConfig)
    assert cfg.image_size == (90, 160) and cfg.queue_length == 1
    assert keys_of(path) == {f.name for f in dataclasses.fields(DataConfig)}


def test_bad_values_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="perception"):
        load_config(CONFIGS / "tiny.yaml", DataConfig, ["perception=lidar"])
    with pytest.raises(ConfigError, match="future_steps must be >= 1"):
        load_config(CONFIGS / "convert.yaml", ConvertConfig, ["future_steps=0"])
