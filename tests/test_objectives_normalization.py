"""ObservationBatchNorm: BatchNorm1d's arithmetic without an integer counter, and NAF with it in front."""

import pytest
import torch
from torch import nn

from nullspace_rl.objectives import NAFLoss, ObjectiveConfigError, make_naf_network, make_target_updater
from nullspace_rl.objectives.normalization import ObservationBatchNorm, make_input_norm

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def test_matches_batchnorm1d_in_training_and_evaluation():
    torch.manual_seed(0)
    ours, ref = ObservationBatchNorm(5), nn.BatchNorm1d(5)
    with torch.no_grad():
        ours.weight.copy_(torch.randn(5)), ours.bias.copy_(torch.randn(5))
        ref.weight.copy_(ours.weight), ref.bias.copy_(ours.bias)
    for _ in range(4):
        x = torch.randn(3, 7, 5) * torch.tensor([1.0, 10.0, 0.1, 3.0, 2.0]) + 4.0  # any leading shape
        torch.testing.assert_close(ours(x), ref(x.reshape(-1, 5)).reshape(3, 7, 5))
    torch.testing.assert_close(ours.running_mean, ref.running_mean)
    torch.testing.assert_close(ours.running_var, ref.running_var)
    ours.eval(), ref.eval()
    x = torch.randn(5)  # a single observation, as when acting
    torch.testing.assert_close(ours(x), ref(x.unsqueeze(0)).squeeze(0))
    assert all(t.is_floating_point() for t in ours.state_dict().values())


def test_untrained_in_evaluation_is_the_identity_and_bad_input_is_refused():
    norm = ObservationBatchNorm(3).eval()
    x = torch.randn(4, 3)
    torch.testing.assert_close(norm(x), x, rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="last dimension of 3"):
        norm(torch.randn(4, 2))
    with pytest.raises(ValueError, match="at least 2 samples"):
        norm.train()(torch.randn(1, 3))
    with pytest.raises(ObjectiveConfigError, match="input_norm.*'layer'"):
        make_input_norm("layer", 3)
    with pytest.raises(ObjectiveConfigError, match="momentum"):
        ObservationBatchNorm(3, momentum=0.0)


def _batch(n, obs, seed=0):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": obs,
        "action": torch.rand(n, 2, generator=g) * 2 - 1,
        "next": {"observation": obs.flip(0), "reward": torch.randn(n, 1, generator=g),
                 "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)},
    }, [n])


def test_naf_in_training_mode_sees_every_feature_standardized():
    """With batch statistics, Q and the loss are unchanged when each observation feature is
    shifted and scaled (s ↦ a ⊙ s + b, a > 0): the network sees the standardized observation
    (exactly so up to eps = 1e-5 against each feature's variance, here at least 0.25)."""
    torch.manual_seed(0)
    qnet = make_naf_network(4, 2, input_norm="batch").train()
    loss = NAFLoss(qnet)
    obs = torch.randn(64, 4)
    a, b = torch.tensor([100.0, 0.5, 3.0, 1.0]), torch.tensor([5.0, -2.0, 0.0, 40.0])
    out, out_scaled = loss(_batch(64, obs)), loss(_batch(64, obs * a + b))
    torch.testing.assert_close(out["pred_value"], out_scaled["pred_value"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out["loss_value"], out_scaled["loss_value"], rtol=1e-4, atol=1e-4)
    plain = NAFLoss(make_naf_network(4, 2))  # without it the scale matters
    assert not torch.allclose(plain(_batch(64, obs))["pred_value"], plain(_batch(64, obs * a + b))["pred_value"])


def test_naf_soft_update_moves_the_target_statistics_too():
    torch.manual_seed(0)
    qnet = make_naf_network(4, 2, input_norm="batch").train()
    loss = NAFLoss(qnet)
    updater = make_target_updater(loss, tau=0.5)
    target_key = ("heads", "input_norm", "running_mean")
    before = loss.target_value_network_params[target_key].clone()
    loss(_batch(64, torch.randn(64, 4) + 10.0))  # moves the current running mean towards 10
    updater.step()
    assert (loss.value_network_params[target_key] > 0.9).all()
    assert (loss.target_value_network_params[target_key] > before + 0.4).all()


def test_a_non_finite_training_batch_leaves_the_running_statistics_alone():
    """In training mode batch norm updates its running statistics in the forward pass: one NaN
    observation would make them NaN for good, and the acting network with them."""
    from nullspace_rl.objectives import NonFiniteLossError

    norm = ObservationBatchNorm(3)
    norm.train()
    norm(torch.randn(8, 3))
    mean, var = norm.running_mean.clone(), norm.running_var.clone()
    batch = torch.randn(8, 3)
    batch[2, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match="non-finite observations in the training batch"):
        norm(batch)
    assert torch.equal(norm.running_mean, mean) and torch.equal(norm.running_var, var)
    norm.eval()
    assert torch.isfinite(norm(torch.zeros(1, 3))).all()
