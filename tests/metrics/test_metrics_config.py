"""configs/metrics.yaml mirrors MetricsConfig; derived values and validation."""

from pathlib import Path

import pytest

from ppad_opt.config import ConfigError, load_config
from ppad_opt.metrics import MetricsConfig

YAML = Path(__file__).resolve().parents[2] / "configs" / "metrics.yaml"


def test_yaml_mirrors_the_defaults():
    assert load_config(YAML, MetricsConfig) == MetricsConfig()


def test_derived_values():
    cfg = MetricsConfig()
    assert cfg.horizon_steps == (2, 4, 6) and cfg.num_steps == 6 and cfg.grid_size == 200
    assert cfg.horizon_keys == ("1s", "2s", "3s", "avg")
    assert [cfg.speed_bucket(v) for v in (0.0, 4.99, 5.0, 12.0)] == [
        "speed:0-5",
        "speed:0-5",
        "speed:5-10",
        "speed:10+",
    ]
    assert cfg.speed_buckets() == ("speed:0-5", "speed:5-10", "speed:10+")


@pytest.mark.parametrize(
    "override", ["horizons_s=[1.25]", "grid_cell_m=0.3", "speed_bucket_edges_mps=[5, 2]"]
)
def test_inconsistent_values_are_rejected(override):
    with pytest.raises(ConfigError):
        load_config(YAML, MetricsConfig, [override])
