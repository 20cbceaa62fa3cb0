"""The networks' layout: the NAF Cholesky factor and torso, the value estimator's gamma, the
initial scaling of every output layer (weights *and* biases, actor *and* critic), scalar inputs."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import ValueEstimators

from nullspace_rl.objectives import (
    NAFLoss,
    ObjectiveConfigError,
    make_ddpg_actor_critic,
    make_naf_network,
)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def _tril_outputs(heads, obs):
    """The raw outputs of the L head, computed from the torso by hand."""
    h = obs
    for layer in heads.torso:
        h = layer(h)
    return heads.tril_head(h)


@pytest.mark.parametrize("diag_offset", [1e-3, 0.0, 0.5])
def test_precision_factor_holds_each_head_output_once(diag_offset):
    """L has d(d+1)/2 free entries: the strictly lower ones are head outputs as they are, the diagonal
    ones are exp(output) + λ. Order-free check: {L_ij (i > j)} ∪ {log(L_ii − λ)} is the multiset of
    the head's outputs."""
    torch.manual_seed(0)
    d = 3
    net = make_naf_network(4, d, hidden=16, output_init_scale=1.0, diag_offset=diag_offset)
    with torch.no_grad():
        net.heads.tril_head.bias.copy_(torch.linspace(-1.5, 1.5, d * (d + 1) // 2))
    obs = torch.randn(8, 4)
    _, _, tril = net.heads(obs)
    with torch.no_grad():
        raw = _tril_outputs(net.heads, obs).double()
    tril = tril.detach().double()
    rows, cols = torch.tril_indices(d, d, offset=-1)
    strictly_lower = tril[:, rows, cols]
    diag = tril.diagonal(dim1=-2, dim2=-1)
    assert torch.equal(torch.triu(tril, diagonal=1), torch.zeros_like(tril))
    assert (strictly_lower.abs() > 0).all()  # the off-diagonal outputs do reach L
    recovered = torch.cat([strictly_lower, torch.log(diag - diag_offset)], dim=-1)
    torch.testing.assert_close(recovered.sort(-1).values, raw.sort(-1).values, rtol=1e-5, atol=1e-5)


def test_diag_offset_keeps_precision_definite_where_exp_underflows():
    """Diagonal outputs of −200: exp underflows to 0 in float32; L_ii = λ keeps det P = λ^{2d} > 0."""
    lam, d = 1e-2, 2
    net = make_naf_network(3, d, hidden=8, diag_offset=lam)
    with torch.no_grad():
        net.heads.tril_head.weight.zero_()
        net.heads.tril_head.bias.copy_(torch.tensor([-200.0, 0.3, -200.0]))  # (0,0), (1,0), (1,1)
    _, _, tril = net.heads(torch.randn(5, 3))
    torch.testing.assert_close(tril.diagonal(dim1=-2, dim2=-1), torch.full((5, d), lam))
    precision = tril.double() @ tril.double().mT
    torch.testing.assert_close(torch.linalg.det(precision), torch.full((5,), lam ** (2 * d), dtype=torch.float64),
                               rtol=1e-4, atol=0)


@pytest.mark.parametrize("layers", [1, 2, 3])
def test_naf_torso_has_num_hidden_layers_tanh_layers(layers):
    net = make_naf_network(5, 2, hidden=16, num_hidden_layers=layers)
    torso = list(net.heads.torso)
    assert [type(m).__name__ for m in torso] == ["Linear", "Tanh"] * layers
    assert [(m.in_features, m.out_features) for m in torso if isinstance(m, torch.nn.Linear)] == \
        [(5, 16)] + [(16, 16)] * (layers - 1)


def test_make_value_estimator_gamma_replaces_the_loss_gamma():
    """The docstring: ``make_value_estimator(gamma=...)`` replaces ``gamma``; an estimator built again
    without one keeps the new value."""
    torch.manual_seed(0)
    net = make_naf_network(3, 2, hidden=8)
    loss = NAFLoss(net, gamma=0.99)
    loss.make_value_estimator(gamma=0.5)
    assert loss.gamma == 0.5
    loss.make_value_estimator(ValueEstimators.TD0)  # rebuilt, gamma not given
    n = 4
    td = TensorDict({"observation": torch.randn(n, 3), "action": torch.zeros(n, 2),
                     "next": {"observation": torch.randn(n, 3), "reward": torch.randn(n, 1),
                              "done": torch.zeros(n, 1, dtype=torch.bool),
                              "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])
    with torch.no_grad():
        v_next, _, _ = net.heads(td["next", "observation"])
    expected = td["next", "reward"].squeeze(-1) + 0.5 * v_next.squeeze(-1)
    torch.testing.assert_close(loss(td)["target_value"], expected)


def test_every_ddpg_output_layer_is_scaled_weight_and_bias():
    torch.manual_seed(0)
    actor_s, critic_s = make_ddpg_actor_critic(3, 2, output_init_scale=0.1)
    torch.manual_seed(0)
    actor_d, critic_d = make_ddpg_actor_critic(3, 2, output_init_scale=1.0)
    for scaled, default in ((actor_s.module.out, actor_d.module.out), (critic_s.module.out, critic_d.module.out)):
        torch.testing.assert_close(scaled.weight, 0.1 * default.weight)
        torch.testing.assert_close(scaled.bias, 0.1 * default.bias)
        assert default.bias.abs().sum() > 0


def test_naf_output_biases_are_scaled_too():
    torch.manual_seed(0)
    scaled = make_naf_network(3, 2, hidden=8, output_init_scale=0.1).heads
    torch.manual_seed(0)
    default = make_naf_network(3, 2, hidden=8, output_init_scale=1.0).heads
    for name in ("value_head", "loc_head", "tril_head"):
        torch.testing.assert_close(getattr(scaled, name).bias, 0.1 * getattr(default, name).bias)


def test_a_scalar_observation_is_refused_by_name():
    actor, critic = make_ddpg_actor_critic(1, 1)
    with pytest.raises(ObjectiveConfigError, match=r"observation must have trailing size 1, got shape \(\)"):
        actor.module(torch.tensor(0.5))
    with pytest.raises(ObjectiveConfigError, match=r"observation must have trailing size 1, got shape \(\)"):
        make_naf_network(1, 1).heads(torch.tensor(0.5))
