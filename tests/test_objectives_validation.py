"""Bad arguments to the NAF network and loss, the target updater and the non-finite loss check."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import ValueEstimators

from nullspace_rl.objectives import (
    NAFHeads,
    NAFLoss,
    NAFQValueNetwork,
    NonFiniteLossError,
    ObjectiveConfigError,
    check_finite_losses,
    make_naf_network,
    make_target_updater,
)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def test_error_types():
    assert issubclass(ObjectiveConfigError, ValueError)
    assert issubclass(NonFiniteLossError, FloatingPointError)


@pytest.mark.parametrize(
    "args, kwargs, words",
    [
        ((0, 2), {}, "obs_dim"),
        ((3, 0), {}, "action_dim"),
        ((2.5, 2), {}, "obs_dim"),
        ((True, 2), {}, "obs_dim"),
        ((3, 2, [-1.0, -1.0, -1.0], 1.0), {}, "action_low"),
        ((3, 2, -1.0, [1.0]), {}, "action_high"),
        ((3, 2, [0.0, 1.0], [1.0, 1.0]), {}, "below"),
        ((3, 2, -math.inf, 1.0), {}, "finite"),
        ((3, 2, "low", 1.0), {}, "action_low"),
        ((3, 2), {"hidden": 0}, "hidden"),
        ((3, 2), {"num_hidden_layers": 0}, "num_hidden_layers"),
        ((3, 2), {"output_init_scale": 0.0}, "output_init_scale"),
        ((3, 2), {"diag_offset": -1e-3}, "diag_offset"),
        ((3, 2), {"observation_key": "action"}, "distinct"),
    ],
)
def test_naf_network_rejects(args, kwargs, words):
    with pytest.raises(ObjectiveConfigError, match=words):
        make_naf_network(*args, **kwargs)


def test_naf_network_rejects_wrong_sizes_at_call():
    net = make_naf_network(3, 2)
    with pytest.raises(ObjectiveConfigError, match="observation"):
        net(TensorDict({"observation": torch.randn(4, 5)}, [4]))
    with pytest.raises(ObjectiveConfigError, match="action"):
        net(TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 3)}, [4]))
    with pytest.raises(ObjectiveConfigError, match="NAFHeads"):
        NAFQValueNetwork(torch.nn.Linear(3, 2))


@pytest.mark.parametrize("gamma", [0.0, -0.5, 1.5, math.nan, "0.99"])
def test_naf_loss_rejects_bad_gamma(gamma):
    with pytest.raises(ObjectiveConfigError, match="gamma"):
        NAFLoss(make_naf_network(3, 2), gamma=gamma)


def test_naf_loss_rejects_other_arguments():
    net = make_naf_network(3, 2)
    with pytest.raises(ObjectiveConfigError, match="NAFQValueNetwork"):
        NAFLoss(NAFHeads(3, 2))
    with pytest.raises(ObjectiveConfigError, match="loss_function"):
        NAFLoss(net, loss_function="huber")
    with pytest.raises(ObjectiveConfigError, match="reduction"):
        NAFLoss(net, reduction="max")
    loss = NAFLoss(net, gamma=1.0)  # undiscounted is allowed
    with pytest.raises(ObjectiveConfigError, match="gamma"):
        loss.make_value_estimator(gamma=0.0)
    with pytest.raises(NotImplementedError):
        loss.make_value_estimator(ValueEstimators.GAE)
    td = TensorDict({"observation": torch.randn(4, 3), "next": {"observation": torch.randn(4, 3)}}, [4])
    with pytest.raises(KeyError, match="action"):
        loss(td)


@pytest.mark.parametrize("tau", [0.0, -0.1, 1.5, math.inf])
def test_target_updater_rejects_bad_tau(tau):
    with pytest.raises(ObjectiveConfigError, match="tau"):
        make_target_updater(NAFLoss(make_naf_network(3, 2)), tau=tau)


@pytest.mark.filterwarnings("ignore:Found an eps value")
def test_target_updater_accepts_tau_one_and_needs_a_loss():
    loss = NAFLoss(make_naf_network(3, 2))
    make_target_updater(loss, tau=1.0).step()
    with pytest.raises(ObjectiveConfigError, match="LossModule"):
        make_target_updater(torch.nn.Linear(2, 2))


def test_check_finite_losses():
    ok = TensorDict({"loss_value": torch.tensor(1.0), "td_error": torch.ones(3), "count": torch.tensor(3)}, [])
    assert check_finite_losses(ok) is ok
    for bad in (math.nan, math.inf):
        td = ok.clone()
        td["td_error"][1] = bad
        with pytest.raises(NonFiniteLossError, match="td_error"):
            check_finite_losses(td)


def test_nan_observation_is_caught_before_backward():
    """By the loss itself, naming the entry, before its network sees it."""
    loss = NAFLoss(make_naf_network(3, 2))
    td = TensorDict(
        {"observation": torch.randn(4, 3), "action": torch.zeros(4, 2),
         "next": {"observation": torch.randn(4, 3), "reward": torch.zeros(4, 1),
                  "done": torch.zeros(4, 1, dtype=torch.bool), "terminated": torch.zeros(4, 1, dtype=torch.bool)}},
        [4],
    )
    td["observation"][0, 0] = math.nan
    with pytest.raises(NonFiniteLossError, match="non-finite values in 'observation'"):
        loss(td)
