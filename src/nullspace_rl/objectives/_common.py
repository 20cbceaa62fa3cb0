"""Helpers shared by the objectives: argument checks, action bounds, the tanh-to-bounds map."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import Bounded

from .errors import NonFiniteLossError, ObjectiveConfigError

Bound = float | Sequence[float] | torch.Tensor


def check_positive_int(value, name: str) -> int:
    """``value`` as an ``int`` if it is a positive integer, else :class:`ObjectiveConfigError`."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ObjectiveConfigError(f"{name} must be a positive integer, got {value!r}")
    return value


def check_real(value, name: str, *, low: float | None = None, high: float | None = None,
               low_inclusive: bool = True, high_inclusive: bool = True) -> float:
    """``value`` as a finite ``float`` inside the given interval, else :class:`ObjectiveConfigError`."""
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ObjectiveConfigError(f"{name} must be a finite number, got {value!r}")
    value = float(value)
    too_low = low is not None and (value < low if low_inclusive else value <= low)
    too_high = high is not None and (value > high if high_inclusive else value >= high)
    if too_low or too_high:
        left = "[" if low_inclusive and low is not None else "("
        right = "]" if high_inclusive and high is not None else ")"
        interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
        raise ObjectiveConfigError(f"{name} must lie in {interval}, got {value}")
    return value


def check_gamma(gamma) -> float:
    """The discount factor, which must lie in ``(0, 1]``."""
    return check_real(gamma, "gamma", low=0.0, high=1.0, low_inclusive=False)


def check_tau(tau) -> float:
    """The soft-update rate, which must lie in ``(0, 1]``."""
    return check_real(tau, "tau", low=0.0, high=1.0, low_inclusive=False)


def as_bounds(action_low: Bound, action_high: Bound, action_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` as float32 tensors of shape ``(action_dim,)``.

    Each bound is a number (broadcast) or a sequence of ``action_dim`` numbers; both must be finite
    and ``low < high`` in every dimension.
    """
    out = []
    for name, bound in (("action_low", action_low), ("action_high", action_high)):
        try:
            t = torch.as_tensor(bound, dtype=torch.float32)
        except (TypeError, ValueError) as err:
            raise ObjectiveConfigError(f"{name} must be a number or a sequence of numbers, got {bound!r}") from err
        if t.ndim == 0:
            t = t.expand(action_dim)
        if t.shape != (action_dim,):
            raise ObjectiveConfigError(
                f"{name} must be a number or have {action_dim} entries (action_dim), got shape {tuple(t.shape)}"
            )
        if not torch.isfinite(t).all():
            raise ObjectiveConfigError(f"{name} must be finite, got {t.tolist()}")
        out.append(t.clone())
    low, high = out
    if not (low < high).all():
        raise ObjectiveConfigError(
            f"action_low must be below action_high in every dimension, got {low.tolist()} and {high.tolist()}"
        )
    return low, high


def bounded_spec(low: torch.Tensor, high: torch.Tensor) -> Bounded:
    """The TorchRL action spec of the box ``[low, high]``."""
    return Bounded(low=low.clone(), high=high.clone(), shape=low.shape, dtype=torch.float32)


def check_trailing_size(x: torch.Tensor, size: int, what: str) -> None:
    """:class:`ObjectiveConfigError` unless ``x.shape[-1] == size``."""
    if x.ndim == 0 or x.shape[-1] != size:
        raise ObjectiveConfigError(f"{what} must have trailing size {size}, got shape {tuple(x.shape)}")


def require_entries(tensordict: TensorDictBase, keys: Sequence[NestedKey], owner: str) -> None:
    """``KeyError`` naming the first of ``keys`` that ``tensordict`` does not hold."""
    present = tensordict.keys(include_nested=True)
    for key in keys:
        if unravel_key(key) not in present:
            raise KeyError(f"{owner}: the tensordict has no entry {unravel_key(key)!r} (it reads {list(keys)})")


def require_finite(tensordict: TensorDictBase, keys: Sequence[NestedKey], owner: str) -> None:
    """:class:`NonFiniteLossError` naming the first entry of ``keys`` that holds a NaN or an infinity."""
    for key in keys:
        if not torch.isfinite(tensordict.get(key)).all():
            raise NonFiniteLossError(f"{owner}: non-finite values in {unravel_key(key)!r}")


class ScaleToBounds(nn.Module):
    r"""Maps ``u ∈ [-1, 1]`` (a tanh output) affinely onto the box ``[low, high]``:
    :math:`a = \mathrm{clip}(c + h \odot u, low, high)`, with centre :math:`c = (high + low)/2` and
    half-range :math:`h = (high - low)/2` (the clip only undoes rounding: ``c ± h`` can miss a bound of
    an asymmetric box by one float step; on a symmetric one it changes nothing).

    The centre and half-range are buffers of the state dict; ``low`` and ``high``, as given, are
    buffers too, not saved (a module built with the same bounds has them). All follow the module
    across devices.
    """

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        self.register_buffer("center", (high + low) / 2)
        self.register_buffer("half_range", (high - low) / 2)
        self.register_buffer("low", low.clone(), persistent=False)
        self.register_buffer("high", high.clone(), persistent=False)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.center + self.half_range * u, self.low, self.high)


def scale_output_layer_(layer: nn.Linear, scale: float) -> nn.Linear:
    """Multiplies a linear layer's default-initialised weight and bias by ``scale`` in place."""
    with torch.no_grad():
        layer.weight.mul_(scale)
        layer.bias.mul_(scale)
    return layer


class LazyInKeys:
    """Mixin for loss modules: ``in_keys`` built by the loss's ``_set_in_keys`` on first use (and
    again when ``_set_in_keys`` runs after ``set_keys``), as TorchRL's own losses do."""

    _in_keys = None

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

