"""What a training run reports: the tqdm bar, TensorBoard scalars and `history.jsonl`.

Only the main process (rank 0) writes; on the others every method is a no-op. `history.jsonl`
(in the output directory) gets one JSON object per logged step and per validation, appended, so
a resumed run continues the same file; it first drops the lines past the step it resumes from
(written after that checkpoint by the run that stopped), so no step appears twice.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from ppad_opt.atomic import atomic_write_text

__all__ = ["RunLogger"]

log = logging.getLogger(__name__)


class RunLogger:
    """Progress bar + TensorBoard (`output_dir/tb`) + `output_dir/history.jsonl` of one run."""

    def __init__(
        self,
        output_dir: Path,
        enabled: bool,
        total_steps: int,
        initial_step: int,
        tensorboard: bool,
        progress: bool,
    ) -> None:
        self.enabled = enabled
        self.history = Path(output_dir) / "history.jsonl"
        self._bar: Any = None
        self._tb: Any = None
        if not enabled:
            return
        self.history.parent.mkdir(parents=True, exist_ok=True)
        if initial_step > 0 and self.history.is_file():
            _drop_after(self.history, initial_step)
        self._bar = tqdm(
            total=total_steps, initial=initial_step, desc="train", unit="step", disable=not progress
        )
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # imported only where used

            self._tb = SummaryWriter(log_dir=str(Path(output_dir) / "tb"))

    def advance(self, steps: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(steps)

    def scalars(self, step: int, values: Mapping[str, float], kind: str = "train") -> None:
        """Write `values` (names like `loss/total`, `lr/default`) at optimizer step `step`."""
        if not self.enabled:
            return
        if self._tb is not None:
            for name, value in values.items():
                self._tb.add_scalar(name, value, global_step=step)
        with self.history.open("a", encoding="utf-8") as f:
            f.write(json.dumps({"kind": kind, "step": step, **values}) + "\n")
        if self._bar is not None and kind == "train":
            shown = {k.split("/", 1)[-1]: f"{v:.4g}" for k, v in values.items() if "loss/" in k}
            self._bar.set_postfix(shown, refresh=False)
        if kind != "train":
            log.info("step %d %s", step, " ".join(f"{k}={v:.4g}" for k, v in values.items()))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        if self._tb is not None:
            self._tb.flush()
            self._tb.close()


def _drop_after(history: Path, step: int) -> None:
    """Rewrite `history` (atomically) without its lines logged after optimizer step `step`."""
    lines = history.read_text(encoding="utf-8").splitlines(keepends=True)
    kept = [line for line in lines if json.loads(line)["step"] <= step]
    if len(kept) < len(lines):
        atomic_write_text(history, "".join(kept))
