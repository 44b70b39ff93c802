"""Tests for ppad_opt.config on a small config tree defined here."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ppad_opt.config import (
    ConfigError,
    apply_overrides,
    config_hash,
    dump_config,
    from_dict,
    load_config,
    to_dict,
)


class Solver(enum.Enum):
    OSQP = "osqp"
    CLARABEL = "clarabel"


@dataclass(frozen=True)
class TrafficConfig:
    idm_headway_s: float = 1.5  # [s]
    num_agents: int = 8
    spawn: bool = True
    kinds: tuple[str, ...] = ("car", "truck")

    def __post_init__(self) -> None:
        if self.idm_headway_s <= 0.0:
            raise ValueError(f"idm_headway_s must be > 0, got {self.idm_headway_s}")


@dataclass(frozen=True)
class WorldConfig:
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    grid_shape: tuple[int, int] = (200, 200)
    preset: Literal["demo", "tiny"] = "tiny"
    seed: int | None = None


@dataclass(frozen=True)
class RefineConfig:
    solver: Solver = Solver.OSQP
    weights: dict[str, float] = field(default_factory=lambda: {"l2": 1.0})
    horizons_s: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0])
    cache_dir: Path | None = None


@dataclass(frozen=True)
class RootConfig:
    name: str
    world: WorldConfig = field(default_factory=WorldConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    lr: float = 1e-3


def write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(tmp_path: Path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path, RootConfig)
    message = str(info.value)
    assert str(path) in message
    return message


# --------------------------------------------------------------------------- building


def test_load_coerces_by_annotation(tmp_path: Path) -> None:
    text = """
name: tiny_run
lr: 1          # int -> float
world:
  grid_shape: [100, 50]
  preset: demo
  seed: null
  traffic: {idm_headway_s: 2e-1, kinds: [bus]}   # YAML 1.1 reads 2e-1 as a string
refine:
  solver: CLARABEL
  weights: {l2: 2, collision: 0.5}
  cache_dir: /tmp/refine_cache
"""
    cfg = load_config(write(tmp_path, text), RootConfig)
    assert cfg.lr == 1.0 and type(cfg.lr) is float
    assert cfg.world.grid_shape == (100, 50) and cfg.world.preset == "demo"
    assert cfg.world.seed is None
    assert cfg.world.traffic == TrafficConfig(idm_headway_s=0.2, kinds=("bus",))
    assert cfg.refine.solver is Solver.CLARABEL
    assert cfg.refine.weights == {"l2": 2.0, "collision": 0.5}
    assert cfg.refine.cache_dir == Path("/tmp/refine_cache")


def test_defaults_fill_missing_keys() -> None:
    assert from_dict(RootConfig, {"name": "x"}) == RootConfig(name="x")


def test_unknown_key_names_dotted_path_file_and_allowed_keys(tmp_path: Path) -> None:
    message = error_of(tmp_path, "name: x\nworld:\n  traffic:\n    idm_headway: 2.0\n")
    assert "world.traffic.idm_headway" in message
    assert "idm_headway_s, num_agents, spawn, kinds" in message
    assert "did you mean 'idm_headway_s'" in message


def test_missing_required_key_is_named(tmp_path: Path) -> None:
    message = error_of(tmp_path, "lr: 0.1\n")
    assert "missing required key 'name'" in message


@pytest.mark.parametrize(
    "text, expected",
    [
        ("world: {traffic: {num_agents: 2.5}}", ["'world.traffic.num_agents'", "int", "2.5"]),
        ("world: {traffic: {spawn: 1}}", ["'world.traffic.spawn'", "bool", "1"]),
        ("world: {traffic: {spawn: 'yes'}}", ["'world.traffic.spawn'", "bool", "'yes'"]),
        ("lr: fast", ["'lr'", "float", "'fast'"]),
        ("lr: true", ["'lr'", "float", "True"]),
        ("world: {preset: paper}", ["'world.preset'", "one of 'demo', 'tiny'", "'paper'"]),
        ("refine: {solver: GUROBI}", ["'refine.solver'", "OSQP, CLARABEL", "'GUROBI'"]),
        ("world: {grid_shape: [1, 2, 3]}", ["'world.grid_shape'", "2 items", "[1, 2, 3]"]),
        ("world: {grid_shape: 5}", ["'world.grid_shape'", "a list", "5"]),
        ("world: {grid_shape: [1, 2.5]}", ["'world.grid_shape[1]'", "int", "2.5"]),
        ("world: 3", ["'world'", "a mapping of WorldConfig fields", "3"]),
        ("refine: {weights: {l2: heavy}}", ["'refine.weights.l2'", "float", "'heavy'"]),
        ("world: {seed: 1.5}", ["'world.seed'", "int | None", "1.5"]),
    ],
)
def test_wrong_type_names_path_expected_type_and_value(
    tmp_path: Path, text: str, expected: list[str]
) -> None:
    message = error_of(tmp_path, "name: x\n" + text + "\n")
    for part in expected:
        assert part in message


def test_post_init_value_error_is_wrapped_with_path_and_file(tmp_path: Path) -> None:
    message = error_of(tmp_path, "name: x\nworld: {traffic: {idm_headway_s: -1}}\n")
    assert "'world.traffic'" in message and "idm_headway_s must be > 0, got -1.0" in message


@pytest.mark.parametrize(
    "text, expected",
    [
        ("- name\n- x\n", "top level must be a mapping"),
        ("", "top level must be a mapping"),
        ("name: [unclosed\n", "not valid YAML"),
        ("name: x\nname: y\n", "duplicate key 'name'"),
    ],
)
def test_bad_files_are_config_errors(tmp_path: Path, text: str, expected: str) -> None:
    assert expected in error_of(tmp_path, text)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"config file not found: .*nope\.yaml"):
        load_config(tmp_path / "nope.yaml", RootConfig)


def test_from_dict_default_source_and_non_dataclass() -> None:
    with pytest.raises(ConfigError, match=r"^<dict>: unknown key 'bogus'"):
        from_dict(RootConfig, {"name": "x", "bogus": 1})
    with pytest.raises(TypeError):
        from_dict(dict, {})


def test_configs_are_frozen() -> None:
    cfg = from_dict(RootConfig, {"name": "x"})
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lr = 0.1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.world.traffic.num_agents = 3  # type: ignore[misc]


# --------------------------------------------------------------------------- overrides


def test_overrides_of_nested_list_bool_enum_literal_null_and_dict_entries() -> None:
    base = RootConfig(name="x", world=WorldConfig(seed=7))
    cfg = apply_overrides(
        base,
        [
            "world.traffic.idm_headway_s=2",
            "world.traffic.spawn=false",
            "world.traffic.kinds=[car, bike]",
            "world.grid_shape=[64, 32]",
            "world.preset=demo",
            "world.seed=null",
            "refine.solver=CLARABEL",
            "refine.weights.collision=5",
            "refine.horizons_s=[0.5, 1]",
            "lr=1e-4",
        ],
    )
    assert cfg.world == WorldConfig(
        traffic=TrafficConfig(idm_headway_s=2.0, spawn=False, kinds=("car", "bike")),
        grid_shape=(64, 32),
        preset="demo",
        seed=None,
    )
    assert cfg.refine.solver is Solver.CLARABEL
    assert cfg.refine.weights == {"l2": 1.0, "collision": 5.0}
    assert cfg.refine.horizons_s == [0.5, 1.0]
    assert cfg.lr == 1e-4
    assert base.world.seed == 7 and base.refine.weights == {"l2": 1.0}  # the input is unchanged


def test_mapping_override_merges_into_section() -> None:
    cfg = apply_overrides(RootConfig(name="x"), ["world.traffic={num_agents: 3}"])
    assert cfg.world.traffic == TrafficConfig(num_agents=3)


@pytest.mark.parametrize(
    "override, expected",
    [
        ("world.traffic.num_agents", "'world.traffic.num_agents' is not of the form"),
        ("=3", "is not of the form"),
        ("world..seed=3", "is not of the form"),
        ("world.trafic.num_agents=3", "unknown key 'world.trafic' (did you mean 'traffic'?)"),
        ("world.traffic.num_agents=many", "'world.traffic.num_agents' expects int"),
        ("world.preset=paper", "'world.preset' expects one of 'demo', 'tiny'"),
        ("world.traffic.idm_headway_s=0", "'world.traffic': idm_headway_s must be > 0"),
        ("lr.value=3", "cannot set 'lr.value': 'lr' is float"),
        ("world={traffic: {bogus: 1}}", "unknown key 'world.traffic.bogus'"),
    ],
)
def test_bad_overrides_name_key_and_source(override: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        apply_overrides(RootConfig(name="x"), [override])
    assert str(info.value).startswith("command line: ")
    assert expected in str(info.value)


def test_load_config_applies_overrides_after_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nlr: 0.5\n")
    assert load_config(path, RootConfig, ["lr=0.25", "name=y"]) == RootConfig(name="y", lr=0.25)
    with pytest.raises(TypeError):
        apply_overrides(RootConfig(name="x"), "lr=1")


# --------------------------------------------------------------------------- dump, hash


def test_to_dict_uses_enum_names_lists_and_strings() -> None:
    cfg = RootConfig(name="x", refine=RefineConfig(cache_dir=Path("/c")))
    d = to_dict(cfg)
    assert d["refine"]["solver"] == "OSQP"
    assert d["world"]["grid_shape"] == [200, 200] and d["world"]["traffic"]["kinds"] == [
        "car",
        "truck",
    ]
    assert d["refine"]["cache_dir"] == "/c"
    yaml.safe_dump(d)  # plain data only


def test_dump_then_load_round_trip(tmp_path: Path) -> None:
    cfg = apply_overrides(
        RootConfig(name="round trip: ünïcode", lr=1e-20),
        ["refine.solver=CLARABEL", "world.seed=3", "refine.cache_dir=/data/x", "world.preset=demo"],
    )
    path = dump_config(cfg, tmp_path / "out" / "resolved.yaml")
    assert path.read_text(encoding="utf-8").startswith(
        f"# RootConfig, config_hash {config_hash(cfg)}"
    )
    assert load_config(path, RootConfig) == cfg
    assert [p.name for p in path.parent.iterdir()] == ["resolved.yaml"]


@settings(max_examples=40, deadline=None)
@given(
    st.builds(
        TrafficConfig,
        idm_headway_s=st.floats(1e-6, 1e6),
        num_agents=st.integers(-(2**40), 2**40),
        spawn=st.booleans(),
        kinds=st.lists(st.text(st.characters(codec="utf-8"), max_size=8), max_size=3).map(tuple),
    ),
    st.sampled_from(["demo", "tiny"]),
    st.none() | st.integers(0, 2**31),
)
def test_round_trip_property(traffic: TrafficConfig, preset: str, seed: int | None) -> None:
    cfg = RootConfig(name="p", world=WorldConfig(traffic=traffic, preset=preset, seed=seed))  # type: ignore[arg-type]
    with tempfile.TemporaryDirectory() as tmp:
        assert load_config(dump_config(cfg, Path(tmp) / "c.yaml"), RootConfig) == cfg


def test_config_hash_is_short_stable_and_canonical() -> None:
    b = from_dict(RootConfig, {"lr": 1.0, "name": "x"})
    h = config_hash(b)
    assert len(h) == 12 and int(h, 16) >= 0
    assert config_hash(apply_overrides(b, ["lr=0.5"])) != h
    canonical = yaml.safe_load(yaml.safe_dump(to_dict(b)))
    expected = hashlib.sha256(
        json.dumps(canonical, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()[:12]
    assert h == expected
    assert config_hash(from_dict(RootConfig, {"name": "x", "lr": 1})) == h  # 1 -> 1.0


def test_strings_with_yaml_line_breaks_round_trip(tmp_path: Path) -> None:
    """NEL / LS / PS read back as spaces from plain YAML scalars (found by hypothesis)."""
    traffic = TrafficConfig(
        idm_headway_s=1.0, num_agents=0, spawn=False, kinds=("\x85", "a\u2028b")
    )
    cfg = RootConfig(name="p", world=WorldConfig(traffic=traffic))
    assert load_config(dump_config(cfg, tmp_path / "c.yaml"), RootConfig) == cfg


@dataclass(frozen=True)
class _Pair:
    a: int = 1
    b: int = 1

    def __post_init__(self) -> None:
        if self.a != self.b:
            raise ValueError(f"a ({self.a}) must equal b ({self.b})")


@dataclass(frozen=True)
class _Holder:
    pair: _Pair = field(default_factory=_Pair)
    extra: _Pair | None = None


def test_overrides_that_must_agree_can_change_together() -> None:
    """Validation runs once after all overrides: a field checked against another one can
    change in the same command line (a width and the width it must equal)."""
    assert apply_overrides(_Holder(), ["pair.a=4", "pair.b=4"]).pair == _Pair(4, 4)
    with pytest.raises(ConfigError, match=r"'pair': a \(4\) must equal b \(1\)"):
        apply_overrides(_Holder(), ["pair.a=4"])
    assert apply_overrides(_Holder(), ["extra.a=2", "extra.b=2"]).extra == _Pair(2, 2)
