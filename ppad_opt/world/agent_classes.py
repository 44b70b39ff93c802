"""Per-category box sizes and speeds of the world's agents.

Sizes are the v1.0-mini category means (w, l, h) [m] quoted in world_facts.md §3; the standard
deviations are rough and only add variety. Barriers are annotated across their length (w > l).
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgentClass:
    """Box size statistics (wlh mean/std [m]) and desired-speed range [m/s] of a category."""

    size_wlh_m: tuple[float, float, float]
    size_std_m: tuple[float, float, float]
    speed_mps: tuple[float, float] | None = None  # None: follows the lane speed limit


AGENT_CLASSES: dict[str, AgentClass] = {
    "vehicle.car": AgentClass((1.92, 4.62, 1.69), (0.12, 0.30, 0.15)),
    "vehicle.truck": AgentClass((2.35, 6.50, 2.62), (0.15, 0.70, 0.25)),
    "vehicle.bus.rigid": AgentClass((2.95, 11.46, 3.80), (0.05, 0.50, 0.10), (8.0, 10.0)),
    "vehicle.trailer": AgentClass((2.28, 10.14, 3.71), (0.10, 0.80, 0.20)),
    "vehicle.construction": AgentClass((2.58, 5.57, 2.38), (0.15, 0.50, 0.20), (4.0, 6.0)),
    "vehicle.motorcycle": AgentClass((0.68, 1.95, 1.47), (0.05, 0.10, 0.05)),
    "vehicle.bicycle": AgentClass((0.64, 1.82, 1.39), (0.04, 0.08, 0.05), (5.0, 7.0)),
    "human.pedestrian.adult": AgentClass((0.68, 0.73, 1.76), (0.06, 0.08, 0.08)),
    "human.pedestrian.child": AgentClass((0.46, 0.45, 1.37), (0.04, 0.04, 0.08)),
    "movable_object.trafficcone": AgentClass((0.47, 0.45, 0.78), (0.03, 0.03, 0.05)),
    "movable_object.barrier": AgentClass((2.32, 0.61, 1.06), (0.20, 0.05, 0.05)),
}


def sample_size(category: str, rng: np.random.Generator) -> np.ndarray:
    """(3,) wlh [m] drawn around the category mean, clipped to +-2 std."""
    cls = AGENT_CLASSES[category]
    mean, std = np.asarray(cls.size_wlh_m), np.asarray(cls.size_std_m)
    return mean + std * np.clip(rng.standard_normal(3), -2.0, 2.0)


def is_cycle(category: str) -> bool:
    return category in ("vehicle.bicycle", "vehicle.motorcycle")
