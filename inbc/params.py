"""One declaration of an estimator's hyperparameters and their constraints, checked in one place.

scikit-learn has the same idea (``_parameter_constraints``), but its validator lives in the private
``sklearn.utils._param_validation``; this is the small public subset INBC needs: numeric intervals,
a fixed set of options, ``None`` where allowed.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


def _is_finite_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Interval:
    """A real (``kind=float``) or integer (``kind=int``) in ``[low, high]``; ``open_low`` excludes ``low``."""

    kind: type
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    none_ok: bool = False

    def check(self, name: str, value: Any) -> Any:
        if value is None and self.none_ok:
            return None
        if not _is_finite_real(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.kind is int and value != int(value):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            raise ValueError(f"{name} must be {'>' if self.open_low else '>='} {self.low:g}, got {value}")
        if self.high is not None and value > self.high:
            raise ValueError(f"{name} must be <= {self.high:g}, got {value}")
        return int(value) if self.kind is int else float(value)


@dataclass(frozen=True)
class Options:
    """One of a fixed tuple of values (strings or booleans); ``index`` codes it for a tensor file."""

    values: tuple

    def check(self, name: str, value: Any) -> Any:
        if isinstance(self.values[0], bool):
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            return bool(value)
        if not isinstance(value, str) or value not in self.values:
            raise ValueError(f"{name} must be one of {self.values}, got {value!r}")
        return value

    def index(self, value: Any) -> int:
        return self.values.index(value)


class Device:
    """A torch device or its name."""

    def check(self, name: str, value: Any) -> Any:
        import torch

        try:
            return torch.device(value)
        except (RuntimeError, TypeError) as exc:
            raise ValueError(f"{name} must be a torch device, got {value!r}: {exc}") from None


Constraint = Interval | Options | Device


def validate_params(params: Mapping[str, Any], constraints: Mapping[str, Constraint]) -> dict[str, Any]:
    """Each value of ``params`` checked (and normalised: ints, floats, devices) by its constraint."""
    unknown = set(params) - set(constraints)
    if unknown:
        raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
    return {name: constraints[name].check(name, value) for name, value in params.items()}
