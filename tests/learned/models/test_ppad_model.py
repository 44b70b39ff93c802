"""The assembled PPAD network: both perception modes, both planners, the loss of eq. 8, the
configs, and a short overfit on a real tiny-world batch that lowers every loss term."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from learned.models.build import build_model
from learned.models.ppad_config import LossWeights, NoisyTrajectoryConfig, PPADConfig
from learned.models.ppad_model import PPAD
from learned.training.train_config import TrainConfig
from ppad_opt.config import load_config
from ppad_opt.data.batch import collate
from ppad_opt.data.cache import open_cache
from ppad_opt.data.dataset import PlanningDataset
from tests.learned.conftest import REPO
from tests.learned.synthetic_batch import synthetic_batch

TINY = REPO / "configs" / "train" / "ppad_tiny.yaml"
ORACLE = REPO / "configs" / "train" / "ppad_oracle_tiny.yaml"

# shrink the tiny YAML further: C = 16, 1 layer everywhere, a 10 x 6 BEV, 3 map points
SMALL = [
    "model.ppad.camera.backbone.base_width=8",
    "model.ppad.camera.fpn.out_channels=16",
    "model.ppad.camera.bev.grid.bev_h=10",
    "model.ppad.camera.bev.grid.bev_w=6",
    "model.ppad.camera.bev.embed_dims=16",
    "model.ppad.camera.bev.num_heads=2",
    "model.ppad.camera.bev.ffn_dims=32",
    "model.ppad.detection.embed_dims=16",
    "model.ppad.detection.num_queries=6",
    "model.ppad.detection.num_layers=1",
    "model.ppad.detection.num_heads=2",
    "model.ppad.detection.ffn_dims=32",
    "model.ppad.map.embed_dims=16",
    "model.ppad.map.num_vectors=4",
    "model.ppad.map.num_layers=1",
    "model.ppad.map.num_heads=2",
    "model.ppad.map.ffn_dims=32",
    "model.ppad.oracle.embed_dims=16",
    "model.ppad.oracle.hidden_dims=16",
    "model.ppad.prediction_planning.embed_dims=16",
    "model.ppad.prediction_planning.num_heads=2",
]


def small_cfg(path: Path = TINY, *overrides: str) -> PPADConfig:
    cfg = load_config(path, TrainConfig, [*SMALL, *overrides]).model.ppad
    assert cfg is not None
    return cfg


def scene_batch(b: int, images: bool, n: int = 20):
    """Two agents (a car ahead, a pedestrian), two map elements, a GT plan at 4 m/s."""
    agent_valid = torch.tensor([[True, True, False]] * b)
    center = torch.tensor([[[0.0, 8.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]] * b)
    points = torch.zeros(b, 2, n, 2)
    points[:, 0, :, 0] = -2.0
    points[:, 0, :, 1] = torch.linspace(-10, 20, n)
    points[:, 1, :, 0] = 4.0
    points[:, 1, :, 1] = torch.linspace(-10, 20, n)
    fut = torch.arange(1, 7, dtype=torch.float32)[:, None] * torch.tensor([0.0, 2.0])
    return synthetic_batch(
        b=b, a=3, m=2, n=n, t=6,
        agent_center=center,
        agent_size_wlh=torch.tensor([[[1.9, 4.5, 1.6], [0.6, 0.6, 1.7], [1.0, 1.0, 1.0]]] * b),
        agent_label=torch.tensor([[0, 5, -1]] * b),
        agent_valid=agent_valid,
        agent_fut_xy=center[:, :, None, :2] + fut[None, None] * 0.5,
        agent_fut_valid=agent_valid[:, :, None].expand(b, 3, 6).clone(),
        map_points=points,
        map_label=torch.tensor([[0, 2]] * b),
        map_valid=torch.ones(b, 2, dtype=torch.bool),
        ego_fut_xy=fut[None].expand(b, 6, 2).clone(),
        images=torch.randn(b, 2, 6, 3, 32, 64) if images else None,
        command=torch.full((b,), 2, dtype=torch.int64),
    )  # fmt: skip


@pytest.mark.parametrize("perception", ["camera", "oracle"])
@pytest.mark.parametrize("b", [1, 3])
def test_forward_loss_and_gradients(perception: str, b: int) -> None:
    torch.manual_seed(0)
    cfg = small_cfg(TINY, f"model.ppad.perception={perception}")
    model = PPAD(cfg).train()
    batch = scene_batch(b, images=perception == "camera")
    out = model(batch)
    assert out.plan.ego_plans.shape == (b, 3, 6, 2)
    assert out.plan.agent_trajectories.shape[-3:] == (6, 6, 2)
    assert out.noisy is not None and out.noisy_start_xy is not None
    loss = model.loss(batch, out)
    assert torch.isfinite(loss.total)
    expected = {"motion_traj", "motion_cls", "plan_l1", "noisy_plan_l1", "plan_collision"}
    if perception == "camera":
        expected |= {"det_cls", "det_bbox", "map_cls", "map_pts"}
    assert expected <= set(loss.terms)
    loss.total.backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None]
    assert not missing, f"no gradient reaches {missing}"
    assert model.plan(batch).shape == (b, 3, 6, 2)


@pytest.mark.parametrize("perception", ["camera", "oracle"])
def test_bf16_autocast_gives_the_float32_losses_and_float32_gradients(perception: str) -> None:
    """`bf16: true` autocasts forward and loss (CUDA in training; the CPU's autocast here has
    the same mixed bfloat16 / float32 inputs to every module). Eval mode: no dropout draws."""
    torch.manual_seed(0)
    model = PPAD(small_cfg(TINY, f"model.ppad.perception={perception}")).eval()
    batch = scene_batch(2, images=perception == "camera")
    full = model.loss(batch, model(batch))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model.loss(batch, model(batch))
    assert low.terms.keys() == full.terms.keys()
    for name, value in full.terms.items():
        assert torch.isfinite(low.terms[name]), name
        torch.testing.assert_close(low.terms[name].float(), value, rtol=0.05, atol=0.02, msg=name)
    low.total.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)


def test_the_noisy_branch_runs_only_in_training() -> None:
    torch.manual_seed(0)
    model = PPAD(small_cfg(ORACLE)).eval()
    out = model(scene_batch(2, images=False))
    assert out.noisy is None and not any(k.startswith("noisy_") for k in model.loss(
        scene_batch(2, images=False), out).terms)  # fmt: skip


def test_zero_planning_weights_train_perception_only() -> None:
    torch.manual_seed(0)
    cfg = replace(small_cfg(TINY), weights=LossWeights(plan=0.0, noisy=0.0))
    model = PPAD(cfg).train()
    batch = scene_batch(1, images=True)
    loss = model.loss(batch, model(batch))
    perception = sum(v for k, v in loss.terms.items() if not k.startswith(("plan_", "noisy_")))
    assert torch.allclose(loss.total, perception)
    assert all(loss.terms[k] == 0 for k in loss.terms if k.startswith(("plan_", "noisy_")))


def test_one_shot_planner_trains_from_the_same_config_with_one_switch() -> None:
    torch.manual_seed(0)
    cfg = small_cfg(
        ORACLE, "model.ppad.planner=one_shot", "model.ppad.noisy_trajectory.enabled=false"
    )
    model = PPAD(cfg).train()
    batch = scene_batch(2, images=False)
    loss = model.loss(batch, model(batch))
    loss.total.backward()
    assert torch.isfinite(loss.total)
    assert all(p.grad is not None for p in model.parameters())


def test_camera_perception_without_images_is_refused() -> None:
    model = PPAD(small_cfg(TINY))
    with pytest.raises(ValueError, match="needs images"):
        model(scene_batch(1, images=False))


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(planner="one_shot"), "noisy_trajectory"),
        (dict(plan_score_threshold=1.0), "plan_score_threshold"),
    ],
)
def test_inconsistent_configs_name_the_field(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        replace(small_cfg(TINY), **change)


def test_a_width_mismatch_names_both_fields() -> None:
    cfg = small_cfg(TINY)
    with pytest.raises(ValueError, match=r"detection\.embed_dims.*prediction_planning"):
        replace(cfg, detection=replace(cfg.detection, embed_dims=32))
    with pytest.raises(ValueError, match="noise_std_m"):
        NoisyTrajectoryConfig(noise_std_m=-1.0)


@pytest.mark.parametrize("name", ["ppad_tiny", "ppad_oracle_tiny", "ppad_vad_tiny", "ppad_paper"])
def test_every_ppad_config_builds(name: str) -> None:
    cfg = load_config(REPO / "configs" / "train" / f"{name}.yaml", TrainConfig)
    with torch.device("meta"):  # sizes only: no memory, no init cost
        model = build_model(cfg.model)
    assert isinstance(model, PPAD) and sum(p.numel() for p in model.parameters()) > 0


def test_overfitting_one_tiny_world_batch_lowers_every_loss_term(tiny_caches) -> None:
    """Camera perception on real rendered images of the tiny world: 25 AdamW steps on one
    batch lower each loss term that is not already zero."""
    torch.manual_seed(0)
    cfg = load_config(TINY, TrainConfig, SMALL)
    data = replace(cfg.data.data, image_size=(32, 64), max_agents=8, max_map_vectors=6)
    assert cfg.model.ppad is not None
    ppad = replace(cfg.model.ppad, noisy_trajectory=NoisyTrajectoryConfig(noise_std_m=0.0))
    ds = PlanningDataset(open_cache(tiny_caches[0]), data)
    batch = collate([ds[i] for i in (2, 6)])
    model = PPAD(ppad).train()
    for m in model.modules():  # no dropout: the same batch gives the same loss curve
        if isinstance(m, torch.nn.Dropout):
            m.p = 0.0
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for _ in range(25):
        loss = model.loss(batch, model(batch))
        if first is None:
            first = {k: v.item() for k, v in loss.terms.items()}
        opt.zero_grad()
        loss.total.backward()
        opt.step()
    last = {k: v.item() for k, v in model.loss(batch, model(batch)).terms.items()}
    assert first is not None
    active = [k for k, v in first.items() if v > 1e-4 and not re.search(r"_d\d+$", k)]
    assert {"det_cls", "map_pts", "motion_traj", "plan_l1"} <= set(active)
    worse = {k: (first[k], last[k]) for k in active if not last[k] < first[k]}
    assert not worse, f"terms that did not go down: {worse}"


def test_the_noisy_branch_is_constrained_from_its_noisy_starts(monkeypatch) -> None:
    """The clean branch's constraint terms see its offsets cumulated from the origin; the noisy
    branch's see the positions it reaches: each step's noisy start plus its offset."""
    import learned.models.ppad_model as ppad_model

    seen: list[torch.Tensor | None] = []
    real = ppad_model.planning_loss

    def recording(*args, **kwargs):
        seen.append(kwargs.get("ego_start_xy"))
        return real(*args, **kwargs)

    monkeypatch.setattr(ppad_model, "planning_loss", recording)
    torch.manual_seed(0)
    model = PPAD(small_cfg(TINY, "model.ppad.perception=oracle")).train()
    batch = scene_batch(2, images=False)
    out = model(batch)
    model.loss(batch, out)
    assert len(seen) == 2 and seen[0] is None
    assert seen[1] is out.noisy.ego_start_xy
    assert not torch.allclose(out.noisy.ego_start_xy[:, :, 1:], out.noisy.ego_plans[:, :, :-1])


def test_detection_and_motion_have_their_own_lambda_1() -> None:
    """VAD's stage 2 lowers detection (and map), not motion: weights.agent scales the
    detection terms, weights.motion the motion terms, each alone."""
    torch.manual_seed(0)
    base = small_cfg(TINY)
    model = PPAD(base).eval()
    batch = scene_batch(2, images=True)
    out = model(batch)
    ones = model.loss(batch, out).terms
    model.cfg = replace(base, weights=LossWeights(agent=0.4, motion=2.0))
    scaled = model.loss(batch, out).terms
    for name, value in ones.items():
        factor = 0.4 if name.startswith("det_") else 2.0 if name.startswith("motion_") else 1.0
        torch.testing.assert_close(scaled[name], factor * value, msg=name)
    assert any(k.startswith("det_") for k in ones) and any(k.startswith("motion_") for k in ones)
