"""Exceptions of the refine layer (qpsolvers style: one root, one class per boundary).

- `RefineError`: the root; catch it to catch anything the refine layer raises on purpose.
- `RefineInputError`: a malformed `RefineInput` (wrong shapes, wrong dtypes, a plan whose length
  does not match the config). Raised on construction (or by `Refiner.refine` for a shape that
  does not fit its config); non-finite *values* are not an input error: the refiner returns a
  fallback result for them (`refine/result.py`).
- `RefineConfigError`: a `RefineConfig` with inconsistent values (a ValueError, so
  `ppad_opt.config.load_config` reports it as a ConfigError naming the file).
"""

from __future__ import annotations

__all__ = ["RefineConfigError", "RefineError", "RefineInputError"]


class RefineError(Exception):
    """Root of every exception the refine layer raises on purpose."""


class RefineInputError(RefineError, ValueError):
    """A `RefineInput` field with the wrong shape or dtype; the message names field and value."""


class RefineConfigError(RefineError, ValueError):
    """A `RefineConfig` field out of range or inconsistent with another; names the field."""
