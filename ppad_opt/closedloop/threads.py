"""One thread for the closed loop's numerics, so results do not depend on the machine.

OpenBLAS (numpy's linear algebra: the tracker's least-squares fits and LQR solves) and torch's
intra-op pool split work by the number of threads, and a different split rounds differently:
the same scenario gave speeds 1e-16 m/s apart with 1 and with 2 BLAS threads, and a closed
loop turns such differences into different trajectories. Every closed-loop process (the
single one, each `--workers` process and each torchrun rank) calls `single_threaded_numerics`
before driving; parallelism comes from running scenarios side by side.
"""

from __future__ import annotations

__all__ = ["single_threaded_numerics"]

_DONE = False


def single_threaded_numerics(torch_too: bool) -> None:
    """Limit BLAS (and, with `torch_too`, torch's intra-op pool) to one thread in this process."""
    global _DONE
    import numpy  # noqa: F401 - load numpy's BLAS so threadpoolctl finds it
    from threadpoolctl import threadpool_limits

    if not _DONE:
        threadpool_limits(limits=1, user_api="blas")
        _DONE = True
    if torch_too:
        import torch

        torch.set_num_threads(1)
