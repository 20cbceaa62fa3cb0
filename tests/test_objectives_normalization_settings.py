"""ObservationBatchNorm: the range of its settings and the smallest training batch."""

import pytest
import torch

from nullspace_rl.objectives import ObjectiveConfigError
from nullspace_rl.objectives.normalization import ObservationBatchNorm


@pytest.mark.parametrize("momentum", [1.5, 2.0])
def test_a_momentum_above_one_is_refused(momentum):
    """The momentum is a weight in (0, 1]: one above 1 is refused by name."""
    with pytest.raises(ObjectiveConfigError, match="momentum"):
        ObservationBatchNorm(3, momentum=momentum)


def test_a_momentum_of_one_keeps_only_the_latest_batch():
    """momentum=1 is accepted and makes the running statistics those of the last training batch."""
    norm = ObservationBatchNorm(2, momentum=1.0)
    x = torch.tensor([[1.0, 10.0], [3.0, 30.0], [5.0, 20.0]])
    norm(x)
    torch.testing.assert_close(norm.running_mean, x.mean(0))
    torch.testing.assert_close(norm.running_var, x.var(0, unbiased=True))


@pytest.mark.parametrize("eps", [0.0, -1e-5])
def test_an_eps_that_is_not_positive_is_refused(eps):
    """eps is added to the variance and must be > 0: zero (a division by zero for a constant feature) is refused."""
    with pytest.raises(ObjectiveConfigError, match="eps"):
        ObservationBatchNorm(3, eps=eps)


@pytest.mark.parametrize("n", [2, 3])
def test_training_mode_accepts_two_or_more_samples(n):
    """Two samples are enough to estimate the batch statistics: a batch of 2 (or 3) normalizes to mean 0."""
    norm = ObservationBatchNorm(3)
    x = torch.arange(3.0 * n).reshape(n, 3) ** 1.5
    y = norm(x)
    assert y.shape == (n, 3)
    torch.testing.assert_close(y.mean(0), torch.zeros(3), atol=1e-6, rtol=0)
    torch.testing.assert_close(norm.running_mean, 0.1 * x.mean(0))
