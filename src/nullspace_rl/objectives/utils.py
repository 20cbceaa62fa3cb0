"""Small training helpers around the losses: the target-network updater and a NaN/inf check."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule, SoftUpdate

from ._common import check_tau
from .errors import NonFiniteLossError, ObjectiveConfigError

__all__ = ["check_finite_losses", "make_target_updater"]


def make_target_updater(loss: LossModule, tau: float = 0.001) -> SoftUpdate:
    r"""``SoftUpdate(loss, tau=tau)`` after checking ``0 < tau <= 1`` (reference: 0.001).

    Each ``updater.step()`` moves every target parameter: :math:`\theta' \leftarrow (1-\tau)\theta' + \tau\theta`.
    Call it after each optimiser step.
    """
    if not isinstance(loss, LossModule):
        raise ObjectiveConfigError(f"loss must be a TorchRL LossModule, got {type(loss).__name__}")
    return SoftUpdate(loss, tau=check_tau(tau))


def check_finite_losses(losses: TensorDictBase) -> TensorDictBase:
    """Returns ``losses`` unchanged if every floating entry is finite, else raises :class:`NonFiniteLossError`.

    Checks all floating-point entries (the ``loss_*`` terms and the diagnostics); the message names
    the offending keys. Meant to be called on a loss module's output before ``backward``.
    """
    bad = [
        key
        for key, value in losses.items(include_nested=True, leaves_only=True)
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not torch.isfinite(value).all()
    ]
    if bad:
        raise NonFiniteLossError(f"non-finite values in loss entries {sorted(map(str, bad))}")
    return losses
