"""configs/train/*.yaml mirror TrainConfig field by field; unknown keys are named errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from learned.training.train_config import TrainConfig
from ppad_opt.config import ConfigError, dump_config, load_config, to_dict
from tests.learned.conftest import REPO

CONFIGS = sorted((REPO / "configs" / "train").glob("*.yaml"))


def _keys(tree: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in tree.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= _keys(v, f"{prefix}{k}.")
    return out


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_each_train_yaml_loads_and_lists_every_field(path: Path, tmp_path: Path):
    cfg = load_config(path, TrainConfig)
    assert _keys(yaml.safe_load(path.read_text())) == _keys(to_dict(cfg))
    assert load_config(dump_config(cfg, tmp_path / "c.yaml"), TrainConfig) == cfg


def test_an_unknown_key_is_named(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("optimizer:\n  lr: 1e-3\n  weight_decai: 0.1\n")
    with pytest.raises(ConfigError, match=r"optimizer\.weight_decai.*did you mean 'weight_decay'"):
        load_config(bad, TrainConfig)


def test_values_are_checked():
    with pytest.raises(ConfigError, match="grad_accum_steps"):
        load_config(CONFIGS[0], TrainConfig, ["optimizer.grad_accum_steps=0"])
    with pytest.raises(ConfigError, match="in_memory needs num_workers 0"):
        load_config(CONFIGS[0], TrainConfig, ["data.num_workers=2", "data.in_memory=true"])
