"""The field checks that :mod:`torchrl_vaenav.config` and :mod:`torchrl_vaenav.plan_config` share: each raises
``ValueError`` naming the field, what it got and what is accepted. Nothing is coerced."""

from __future__ import annotations

import math

MAX_SEED = 2**63 - 1  # torch.manual_seed's and numpy's seeds both take any integer in 0..MAX_SEED


def is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def positive(name: str, value, *, integer: bool = False, allow_zero: bool = False) -> None:
    """A finite number (an ``int`` when ``integer``) > 0, or >= 0 with ``allow_zero``; bools are refused."""
    ok = (isinstance(value, int) and not isinstance(value, bool)) if integer else is_number(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = "integer" if integer else "number"
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite {kind} {bound}, got {value!r}")


def optional_positive(name: str, value) -> None:
    if value is not None and not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
        raise ValueError(f"{name} must be a positive integer or null (None), got {value!r}")


def seed(name: str, value) -> None:
    if not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEED):
        raise ValueError(f"{name} must be a non-negative integer (0..2**63-1), got {value!r}")


def choice(name: str, value, accepted) -> None:
    if not isinstance(value, str) or value not in accepted:
        raise ValueError(f"{name}: unknown {value!r}; accepted: {list(accepted)}")


def text(name: str, value, *, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not isinstance(value, str) or not value.strip():
        extra = " or null (None)" if optional else ""
        raise ValueError(f"{name} must be a non-empty string{extra}, got {value!r}")


def flag(name: str, value) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")
