r"""Batch normalization of a network's input, usable inside TorchRL losses with target networks.

:class:`ObservationBatchNorm` computes, per input feature :math:`j`,

.. math::

    y_j = \gamma_j \, \frac{x_j - m_j}{\sqrt{v_j + \epsilon}} + \beta_j,

with :math:`(m, v)` the mean and the biased variance of the current batch in training mode, and the
running estimates :math:`m \leftarrow (1-\rho) m + \rho\,\bar x`, :math:`v \leftarrow (1-\rho) v +
\rho\, s^2` (:math:`s^2` the unbiased batch variance) in evaluation mode -- the arithmetic of
:class:`torch.nn.BatchNorm1d`, over any leading batch shape (``BatchNorm1d`` takes ``(N, C)`` or
``(N, C, L)`` with the features in dimension 1); training mode needs at least two samples.

In a target network: TorchRL's :class:`~torchrl.objectives.SoftUpdate` moves the target copy's
parameters (:math:`\gamma, \beta`) towards the online ones, not its running statistics (buffers);
a target copy evaluated in training mode, as :class:`~nullspace_rl.objectives.NAFLoss` evaluates
it, normalizes with the batch's own statistics and updates its running estimates from the batches it
sees, with momentum :math:`\rho`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._common import check_positive_int, check_real
from .errors import NonFiniteLossError, ObjectiveConfigError

__all__ = ["ObservationBatchNorm", "INPUT_NORMS", "make_input_norm"]

INPUT_NORMS = ("none", "batch")


class ObservationBatchNorm(nn.Module):
    r"""Batch normalization over the last dimension (``num_features``), affine, with running statistics.

    Args:
        num_features: size of the last dimension of the input.
        momentum: :math:`\rho`, the weight of each training batch in the running statistics
            (``BatchNorm1d``'s default 0.1).
        eps: :math:`\epsilon` added to the variance (``BatchNorm1d``'s default 1e-5).

    The affine weight starts at 1 and the bias at 0, the running mean at 0 and the running
    variance at 1, so an untrained module in evaluation mode is the identity up to ``eps``.
    """

    def __init__(self, num_features: int, *, momentum: float = 0.1, eps: float = 1e-5):
        super().__init__()
        self.num_features = check_positive_int(num_features, "num_features")
        self.momentum = check_real(momentum, "momentum", low=0.0, high=1.0, low_inclusive=False)
        self.eps = check_real(eps, "eps", low=0.0, low_inclusive=False)
        self.weight = nn.Parameter(torch.ones(num_features))
        self.bias = nn.Parameter(torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.num_features:
            raise ValueError(f"ObservationBatchNorm: expected a last dimension of {self.num_features}, "
                             f"got shape {tuple(x.shape)}")
        flat = x.reshape(-1, self.num_features)
        if self.training and flat.shape[0] < 2:
            raise ValueError("ObservationBatchNorm: training mode needs a batch of at least 2 samples "
                             f"to estimate the statistics, got shape {tuple(x.shape)}; act in eval() mode")
        if self.training and not torch.isfinite(flat).all():  # the update below would make them NaN for good
            raise NonFiniteLossError("ObservationBatchNorm: non-finite observations in the training batch; "
                                     "the running statistics are left as they were")
        y = F.batch_norm(flat, self.running_mean, self.running_var, self.weight, self.bias,
                         training=self.training, momentum=self.momentum, eps=self.eps)
        return y.reshape(x.shape)

    def extra_repr(self) -> str:
        return f"{self.num_features}, momentum={self.momentum}, eps={self.eps}"


def make_input_norm(kind: str, num_features: int) -> nn.Module:
    """``"none"``: :class:`torch.nn.Identity`; ``"batch"``: :class:`ObservationBatchNorm`."""
    if kind == "none":
        return nn.Identity()
    if kind == "batch":
        return ObservationBatchNorm(num_features)
    raise ObjectiveConfigError(f"input_norm must be one of {INPUT_NORMS}, got {kind!r}")
