"""NAF: the quadratic Q-function, its greedy action, positive-definite P, the TD loss, keys, targets, learning."""

import re

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.modules import OrnsteinUhlenbeckProcessModule

from nullspace_rl.objectives import (
    NAFLoss,
    NAFStateValue,
    NonFiniteLossError,
    ObjectiveConfigError,
    check_finite_losses,
    make_naf_network,
    make_target_updater,
)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

OBS, ACT = 4, 3


def batch(n, *, obs_dim=OBS, action_dim=ACT, seed=0, obs="observation", act="action",
          reward="reward", done="done", terminated="terminated"):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            obs: torch.randn(n, obs_dim, generator=g),
            act: torch.rand(n, action_dim, generator=g) * 2 - 1,
            "next": {
                obs: torch.randn(n, obs_dim, generator=g),
                reward: torch.randn(n, 1, generator=g),
                done: torch.zeros(n, 1, dtype=torch.bool),
                terminated: torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


@pytest.fixture
def net():
    torch.manual_seed(0)
    return make_naf_network(OBS, ACT, [-2.0, 0.0, -1.0], [1.0, 3.0, 1.0])


def test_q_is_the_quadratic_form_of_the_heads(net):
    td = net(batch(16))
    v, mu, tril = net.heads(td["observation"])
    assert torch.equal(td["state_value"], v) and torch.equal(td["loc"], mu)
    assert torch.equal(td["precision_tril"], tril)
    assert torch.equal(tril, torch.tril(tril)) and (tril.diagonal(dim1=-2, dim2=-1) > 0).all()
    precision = tril @ tril.mT
    d = td["action"] - mu
    expected = v - 0.5 * torch.einsum("bi,bij,bj->b", d, precision, d).unsqueeze(-1)
    torch.testing.assert_close(td["state_action_value"], expected)
    assert td["state_action_value"].shape == (16, 1)


def test_greedy_action_is_the_maximiser_and_inside_the_box(net):
    obs = torch.randn(32, OBS)
    v, mu, _ = net.heads(obs)
    at_mu = net(TensorDict({"observation": obs, "action": mu}, [32]))["state_action_value"]
    torch.testing.assert_close(at_mu, v)
    actions = torch.rand(200, 32, ACT) * 6 - 3
    q = net(TensorDict({"observation": obs.expand(200, 32, OBS), "action": actions}, [200, 32]))
    assert (q["state_action_value"] <= v).all()
    low, high = torch.tensor([-2.0, 0.0, -1.0]), torch.tensor([1.0, 3.0, 1.0])
    assert ((mu >= low) & (mu <= high)).all()
    greedy = net.greedy_actor()(TensorDict({"observation": obs}, [32]))
    torch.testing.assert_close(greedy["action"], mu)


def test_next_state_without_action_gets_only_the_heads(net):
    td = net(TensorDict({"observation": torch.randn(5, OBS)}, [5]))
    assert "state_value" in td.keys() and "state_action_value" not in td.keys()


@pytest.mark.parametrize("input_norm", ["none", "batch"])
def test_state_value_network_writes_the_networks_v_alone(input_norm):
    """The state-value module writes V bit for bit as the whole network does, nothing else, and
    follows the shared parameters."""
    torch.manual_seed(0)
    net = make_naf_network(OBS, ACT, input_norm=input_norm)
    value_net = net.state_value_network()
    assert isinstance(value_net, NAFStateValue)
    assert value_net.in_keys == ["observation"] and value_net.out_keys == ["state_value"]
    obs = torch.randn(7, OBS)
    full = net(TensorDict({"observation": obs}, [7]))["state_value"]
    alone = value_net(TensorDict({"observation": obs}, [7]))
    assert set(alone.keys()) == {"observation", "state_value"}
    assert torch.equal(alone["state_value"], full)
    with torch.no_grad():
        net.heads.value_head.bias.add_(2.0)
    moved = value_net(TensorDict({"observation": obs}, [7]))["state_value"]
    torch.testing.assert_close(moved, full + 2.0)
    with pytest.raises(ObjectiveConfigError, match="heads must be a NAFHeads module, got Linear"):
        NAFStateValue(torch.nn.Linear(OBS, 1), "observation", "state_value")
    with pytest.raises(ValueError, match="observation"):  # the heads' own check of the trailing size
        value_net(TensorDict({"observation": torch.randn(7, OBS + 1)}, [7]))
    for module in (net, value_net):
        with pytest.raises(KeyError, match="reads the observation from 'observation'"):
            module(TensorDict({"obs": obs}, [7]))


def test_loss_target_uses_the_state_value_network_under_the_target_parameters(net):
    """The TD target's network is the V-only module, and its names take the target parameters."""
    loss = NAFLoss(net)
    assert isinstance(loss.value_estimator.value_network, NAFStateValue)
    td = batch(8)
    with torch.no_grad():
        loss.target_value_network_params["heads", "value_head", "bias"].add_(3.0)
        with loss.target_value_network_params.to_module(net):
            v_next, _, _ = net.heads(td["next", "observation"])
    expected = td["next", "reward"].squeeze(-1) + 0.99 * v_next.squeeze(-1)
    torch.testing.assert_close(loss(td)["target_value"], expected)


@pytest.mark.parametrize("obs_scale", [1.0, 1e3, 1e6])
@pytest.mark.parametrize("head_scale", [1.0, 30.0])
def test_precision_is_positive_definite(net, obs_scale, head_scale):
    with torch.no_grad():
        net.heads.tril_head.weight.mul_(head_scale)
        net.heads.tril_head.bias.mul_(head_scale)
    _, _, tril = net.heads(torch.randn(256, OBS) * obs_scale)
    assert torch.isfinite(tril).all()
    precision = tril.double() @ tril.double().mT
    torch.linalg.cholesky(precision)  # raises if not positive definite
    assert (torch.linalg.eigvalsh(precision) > 0).all()


def test_loss_value_reaches_every_head(net):
    loss = NAFLoss(net)
    out = check_finite_losses(loss(batch(64)))
    out["loss_value"].backward()
    for name in ("torso", "value_head", "loc_head", "tril_head"):
        grads = [p.grad for p in getattr(net.heads, name).parameters()]
        assert all(g is not None and g.abs().sum() > 0 for g in grads), name
    assert set(out.keys()) == {
        "loss_value", "td_error", "pred_value", "target_value", "pred_value_max", "target_value_max"
    }
    assert not out["pred_value"].requires_grad and not out["target_value"].requires_grad


def test_target_bootstraps_on_terminated_not_done(net):
    gamma = 0.9
    loss = NAFLoss(net, gamma=gamma)
    td = batch(4)
    td["next", "done"] = torch.tensor([[False], [True], [True], [False]])
    td["next", "terminated"] = torch.tensor([[False], [False], [True], [False]])
    out = loss(td)
    with torch.no_grad():
        v_next, _, _ = net.heads(td["next", "observation"])
    keep = torch.tensor([1.0, 1.0, 0.0, 1.0])  # row 1 is truncated: it still bootstraps
    expected = td["next", "reward"].squeeze(-1) + gamma * keep * v_next.squeeze(-1)
    torch.testing.assert_close(out["target_value"], expected)
    torch.testing.assert_close(out["td_error"], (out["pred_value"] - expected) ** 2)
    torch.testing.assert_close(td["td_error"], out["td_error"])  # priority written into the input


def test_target_uses_the_target_parameters_until_soft_update(net):
    loss = NAFLoss(net)
    tau = 0.001
    updater = make_target_updater(loss, tau=tau)
    td = batch(32)
    before = loss(td.clone())["target_value"]
    old_target = loss.target_value_network_params.clone()
    optim = torch.optim.SGD(loss.parameters(), lr=0.5)
    loss(td.clone())["loss_value"].backward()
    optim.step()
    torch.testing.assert_close(loss(td.clone())["target_value"], before)  # online moved, target did not
    updater.step()
    online = loss.value_network_params
    moved = 0
    for key, target in loss.target_value_network_params.items(True, True):
        source = online.get(key)
        if not source.requires_grad:
            continue
        expected = old_target.get(key) + tau * (source.data - old_target.get(key))
        torch.testing.assert_close(target, expected)
        moved += int(not torch.equal(target, old_target.get(key)))
    assert moved > 0
    assert not torch.equal(loss(td.clone())["target_value"], before)


def test_delay_value_false_uses_the_current_parameters(net):
    loss = NAFLoss(net, delay_value=False)
    td = batch(8)
    with torch.no_grad():
        net.heads.value_head.bias.add_(1.0)
        v_next, _, _ = net.heads(td["next", "observation"])
    expected = td["next", "reward"].squeeze(-1) + 0.99 * v_next.squeeze(-1)
    torch.testing.assert_close(loss(td)["target_value"], expected)


def test_set_keys_renames(net):
    torch.manual_seed(0)
    renamed = make_naf_network(
        OBS, ACT, [-2.0, 0.0, -1.0], [1.0, 3.0, 1.0], observation_key="obs", action_key="act"
    )
    renamed.load_state_dict(net.state_dict())
    plain_td = batch(16)
    renamed_td = batch(16, obs="obs", act="act", reward="r", done="d", terminated="term")
    renamed_td["next", "term"][3] = True
    plain_td["next", "terminated"][3] = True

    loss = NAFLoss(renamed)
    assert loss.tensor_keys.action == "act"
    loss.set_keys(reward="r", done="d", terminated="term")
    assert {"act", "obs", ("next", "r"), ("next", "d"), ("next", "term"), ("next", "obs")} <= set(loss.in_keys)
    expected = NAFLoss(net)(plain_td)
    got = loss(renamed_td)
    torch.testing.assert_close(got["loss_value"], expected["loss_value"])
    torch.testing.assert_close(got["target_value"], expected["target_value"])

    # the scored action can be read from another entry than the network's own input key
    renamed_td["exploratory_action"] = renamed_td["act"]
    del renamed_td["act"]
    loss.set_keys(action="exploratory_action", priority="prio")
    torch.testing.assert_close(loss(renamed_td)["loss_value"], expected["loss_value"])
    assert "prio" in renamed_td.keys()

    with pytest.raises(ObjectiveConfigError, match="not written"):
        loss.set_keys(state_value="value")
    with pytest.raises(ObjectiveConfigError, match="state-value module"):
        NAFLoss(net).set_keys(state_value="loc")  # written by the network, but not V
    with pytest.raises(ObjectiveConfigError, match=r"'q' is not where the NAF network writes Q"):
        NAFLoss(net).set_keys(state_action_value="q")
    with pytest.raises(ObjectiveConfigError, match=r"'state_value' is not where the NAF network writes Q"):
        NAFLoss(net).set_keys(state_action_value="state_value")  # written by the network, but V, not Q
    with pytest.raises(ValueError):
        loss.set_keys(not_a_key="x")


def test_refused_set_keys_leaves_the_keys_as_they_were(net):
    loss = NAFLoss(net)
    loss.make_value_estimator()
    td = batch(8)
    expected = loss(td.clone())["loss_value"]
    with pytest.raises(ObjectiveConfigError, match="state-value module"):
        loss.set_keys(reward="r", state_value="foo")
    assert loss.tensor_keys.state_value == "state_value" and loss.tensor_keys.reward == "reward"
    torch.testing.assert_close(loss(td.clone())["loss_value"], expected)


@pytest.mark.parametrize("key", ["observation", ("next", "observation"), "action", ("next", "reward"),
                                 ("next", "done"), ("next", "terminated")])
def test_a_missing_entry_is_named(net, key):
    td = batch(8)
    del td[key]
    with pytest.raises(KeyError, match=re.escape(repr(key))):
        NAFLoss(net)(td)


def test_empty_batch_and_prioritized_weights_setting_are_checked(net):
    with pytest.raises(ObjectiveConfigError, match="empty batch"):
        NAFLoss(net)(batch(8)[:0])
    with pytest.raises(ObjectiveConfigError, match="use_prioritized_weights"):
        NAFLoss(net, use_prioritized_weights="no")


def test_non_finite_next_observation_is_refused_before_the_statistics_change():
    net = make_naf_network(OBS, ACT, -1.0, 1.0, input_norm="batch")
    loss = NAFLoss(net)
    td = batch(8)
    td["next", "observation"][2, 0] = float("nan")
    before = {k: v.clone() for k, v in loss.state_dict().items() if "running" in k}
    with pytest.raises(NonFiniteLossError, match=re.escape(repr(("next", "observation")))):
        loss(td)
    after = {k: v for k, v in loss.state_dict().items() if "running" in k}
    assert before.keys() == after.keys() and len(before) > 0
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_gamma_loss_function_and_reduction_options(net):
    td = batch(8)
    per_sample = NAFLoss(net, reduction="none")(td.clone())["loss_value"]
    assert per_sample.shape == (8,)
    torch.testing.assert_close(NAFLoss(net)(td.clone())["loss_value"], per_sample.mean())
    smooth = NAFLoss(net, loss_function="smooth_l1")(td.clone())
    err = smooth["pred_value"] - smooth["target_value"]
    expected = torch.nn.functional.smooth_l1_loss(err, torch.zeros_like(err))
    torch.testing.assert_close(smooth["loss_value"], expected)

    loss = NAFLoss(net, gamma=0.99)
    loss.make_value_estimator(gamma=0.5)
    out = loss(td.clone())
    with torch.no_grad():
        v_next, _, _ = net.heads(td["next", "observation"])
    torch.testing.assert_close(out["target_value"], td["next", "reward"].squeeze(-1) + 0.5 * v_next.squeeze(-1))


def test_greedy_actor_shares_parameters_and_drives_ou_exploration(net):
    loss = NAFLoss(net)
    actor = net.greedy_actor()
    obs = TensorDict({"observation": torch.randn(6, OBS)}, [6])
    before = actor(obs.clone())["action"].detach()
    optim = torch.optim.SGD(loss.parameters(), lr=1.0)
    loss(batch(32))["loss_value"].backward()
    optim.step()
    after = actor(obs.clone())["action"].detach()
    assert not torch.allclose(before, after)

    torch.manual_seed(1)
    explore = TensorDictSequential(actor, OrnsteinUhlenbeckProcessModule(spec=actor.spec, theta=0.15, sigma=0.2))
    td = obs.clone()
    td["is_init"] = torch.ones(6, 1, dtype=torch.bool)
    noisy = explore(td)["action"].detach()
    assert noisy.shape == (6, ACT) and not torch.allclose(noisy, after)
    low, high = torch.tensor([-2.0, 0.0, -1.0]), torch.tensor([1.0, 3.0, 1.0])
    assert ((noisy >= low) & (noisy <= high)).all()


def test_naf_learns_a_one_step_contextual_problem():
    """Reward -(a + s)^2, episodes of one step: the greedy action must approach a*(s) = -s."""
    torch.manual_seed(0)
    net = make_naf_network(1, 1, -1.0, 1.0, hidden=64)
    loss = NAFLoss(net, gamma=0.99)
    updater = make_target_updater(loss, tau=0.001)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(0)
    for _ in range(400):
        s = torch.rand(128, 1, generator=g) * 1.6 - 0.8
        a = torch.rand(128, 1, generator=g) * 2 - 1
        end = torch.ones(128, 1, dtype=torch.bool)
        td = TensorDict(
            {"observation": s, "action": a,
             "next": {"observation": s, "reward": -(a + s) ** 2, "done": end, "terminated": end.clone()}},
            [128],
        )
        out = check_finite_losses(loss(td))
        optim.zero_grad()
        out["loss_value"].backward()
        torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
        optim.step()
        updater.step()
    s = torch.linspace(-0.8, 0.8, 17).unsqueeze(-1)
    with torch.no_grad():
        greedy = net.greedy_actor()(TensorDict({"observation": s}, [17]))["action"]
    assert (greedy + s).abs().max() < 0.1


def test_the_greedy_action_and_the_actor_spec_keep_to_an_asymmetric_box():
    """``c ± h`` of an asymmetric float32 box can miss its bounds by a float step; μ and the spec must not."""
    low, high = [-2.3046653, -0.92226845], [0.33118099, 1.1783038]
    net = make_naf_network(OBS, 2, low, high, hidden=8)
    with torch.no_grad():
        net.heads.loc_head.bias.copy_(torch.tensor([50.0, -50.0]))  # tanh saturated: μ at the corners
    mu = net.heads.greedy_action(torch.zeros(1, OBS))
    box_low, box_high = torch.tensor(low), torch.tensor(high)
    assert mu[0, 0] == box_high[0] and mu[0, 1] == box_low[1]
    spec = net.greedy_actor().spec["action"]
    assert torch.equal(spec.space.low, box_low) and torch.equal(spec.space.high, box_high)
