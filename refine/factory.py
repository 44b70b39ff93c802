"""`make_refiner`: the refiner of a config's `backend` (osqp | qpsolvers | nlp).

The alternative backends are imported only when asked for (casadi and qpsolvers load slowly).
"""

from __future__ import annotations

from refine.config import RefineConfig
from refine.solver import Refiner

__all__ = ["make_refiner"]


def make_refiner(cfg: RefineConfig | None = None) -> Refiner:
    """A refiner for cfg.backend: `Refiner` (persistent OSQP), `QpsolversRefiner`
    (cfg.qp_solver through qpsolvers) or `NlpRefiner` (bicycle model, ipopt)."""
    cfg = cfg if cfg is not None else RefineConfig()
    if cfg.backend == "qpsolvers":
        from refine.backends.qpsolvers_backend import QpsolversRefiner

        return QpsolversRefiner(cfg, solver=cfg.qp_solver)
    if cfg.backend == "nlp":
        from refine.backends.nlp_refiner import NlpRefiner

        return NlpRefiner(cfg)
    return Refiner(cfg)
