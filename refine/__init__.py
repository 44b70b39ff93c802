"""The optimisation refinement layer (numpy/scipy/osqp). Never imports torch.

    from refine import RefineConfig, RefineInput, Refiner
    result = Refiner(RefineConfig()).refine(RefineInput(plan_xy=plan, ego_velocity_mps=v0))

`make_refiner(cfg)` picks the backend (osqp, qpsolvers, nlp); `build_problem` gives the QP
matrices (for other solvers); `RefineResult` says what changed.
"""

from refine.config import RefineConfig
from refine.exceptions import RefineConfigError, RefineError, RefineInputError
from refine.factory import make_refiner
from refine.inputs import RefineInput
from refine.problem import Linearisation, RefineProblem, build_problem
from refine.result import RefineResult, ViolationReport
from refine.solver import Refiner

__all__ = [
    "Linearisation",
    "RefineConfig",
    "RefineConfigError",
    "RefineError",
    "RefineInput",
    "RefineInputError",
    "RefineProblem",
    "RefineResult",
    "Refiner",
    "ViolationReport",
    "build_problem",
    "make_refiner",
]
