"""SAC-RLPD: every loss against a hand computation, the sampler's 50/50 slices, masks, Polyak,
the batched ensemble, checkpoints, and a small learning check.

Hand computations run in float64 with plain tensor ops, one critic head at a time, reading the
weights out of the state dicts, so they share no code with the agent.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from viva_lerobot.rl import (
    SACRLPD,
    EnsembleMLP,
    OfflineData,
    ReplayBuffer,
    SACRLPDConfig,
    critic_loss,
    sample_symmetric,
    temperature_loss,
)
from viva_lerobot.rl.networks import LAYER_NORM_EPS

OBS, ACT, E = 3, 2, 4


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks run fastest on one thread, and stay fast on a busy shared machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# The precision a hand-computation test checks, and its tolerance. float32 agrees with the float64 hand
# computation to float32 rounding. In bf16 the critics' hidden layers round their inputs to bf16 (unit roundoff
# u = 2^-9, 8 bits of mantissa) and accumulate in float32: a few roundings of that size per layer, on values of
# order one here, so 8u of the quantity's scale (about 0.016) bounds them; the test that fails under float32's
# tolerance in bf16 (about 2.5e-3 seen on an AVX-512 BF16 EPYC) passes this one, and a wrong formula does not
# (its errors are of order one).
BF16_U = 2.0**-9
PRECISIONS = {"no": 1e-5, "bf16": 8 * BF16_U}
precision_param = pytest.mark.parametrize("precision", list(PRECISIONS))


def close(got: torch.Tensor, expected: torch.Tensor, precision: str) -> None:
    tol = PRECISIONS[precision] * max(1.0, float(expected.abs().max()))
    torch.testing.assert_close(got.double(), expected.double(), rtol=0, atol=tol)


def tiny_agent(**overrides) -> SACRLPD:
    """Pinned to float32 unless a test asks for bf16: `auto` would pick bf16 on a bf16 CPU."""
    cfg = SACRLPDConfig(**{"num_critics": E, "critic_subset": 2, "hidden_dims": (5, 4), "batch_size": 6,
                           "init_temperature": 0.5, "gamma": 0.9, "seed": 1, "precision": "no", **overrides})
    agent = SACRLPD(OBS, ACT, cfg)
    gen = torch.Generator().manual_seed(123)
    with torch.no_grad():  # non-trivial weights everywhere, LayerNorm scales and offsets included
        for module in (agent.critic, agent.target_critic, agent.actor):
            for p in module.parameters():
                p.copy_(0.7 * torch.randn(p.shape, generator=gen))
    return agent


def tiny_batch(n: int = 6, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "observations": torch.randn(n, OBS, generator=g),
        "actions": torch.rand(n, ACT, generator=g) * 2 - 1,
        "rewards": torch.randn(n, generator=g),
        "next_observations": torch.randn(n, OBS, generator=g),
        "masks": torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0, 1.0][:n]),
    }


def hand_q(state: dict, k: int, obs: torch.Tensor, actions: torch.Tensor, num_hidden: int = 2) -> torch.Tensor:
    """Head k of the critic: Linear -> LayerNorm -> ReLU per hidden layer, then Linear -> 1."""
    sd = {name: v.double() for name, v in state.items()}
    x = torch.cat([obs, actions], -1).double()
    for i in range(num_hidden):
        x = x @ sd[f"mlp.linears.{i}.weight"][k] + sd[f"mlp.linears.{i}.bias"][k, 0]
        mu = x.mean(-1, keepdim=True)
        var = ((x - mu) ** 2).mean(-1, keepdim=True)
        x = (x - mu) / torch.sqrt(var + LAYER_NORM_EPS)
        x = x * sd[f"mlp.norms.{i}.weight"][k, 0] + sd[f"mlp.norms.{i}.bias"][k, 0]
        x = torch.where(x > 0, x, torch.zeros_like(x))
    return (x @ sd["mlp.head.weight"][k] + sd["mlp.head.bias"][k, 0])[:, 0]


def hand_actor(state: dict, obs: torch.Tensor, noise: torch.Tensor):
    """a = tanh(mean + std * noise) and log pi(a) by the change-of-variables formula."""
    sd = {name: v.double() for name, v in state.items()}
    x = obs.double()
    for i in (0, 2):  # trunk: Linear, ReLU, Linear, ReLU
        x = torch.relu(x @ sd[f"trunk.{i}.weight"].T + sd[f"trunk.{i}.bias"])
    mean = x @ sd["mean.weight"].T + sd["mean.bias"]
    log_std = torch.clamp(x @ sd["log_std.weight"].T + sd["log_std.bias"], -20.0, 2.0)
    std = torch.exp(log_std)
    u = mean + std * noise.double()
    a = torch.tanh(u)
    gauss = -((u - mean) ** 2) / (2 * std**2) - torch.log(std) - 0.5 * math.log(2 * math.pi)
    log_prob = gauss.sum(-1) - torch.log(1 - a**2).sum(-1)
    return a, log_prob


def generator_copy(agent: SACRLPD) -> torch.Generator:
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    return g


# ------------------------------------------------------------------------------- critic
@precision_param
@pytest.mark.parametrize("backup_entropy", [True, False])
def test_critic_target_equals_hand_computation(backup_entropy, precision):
    agent = tiny_agent(backup_entropy=backup_entropy, precision=precision)
    b = tiny_batch()
    next_actions = torch.tanh(torch.randn(6, ACT, generator=torch.Generator().manual_seed(5)))
    next_log_probs = torch.tensor([0.3, -1.2, 2.0, 0.1, -0.4, 0.9])
    members = torch.tensor([2, 0])

    got = agent.compute_critic_target(b["rewards"], b["masks"], b["next_observations"], next_actions,
                                      next_log_probs, members)

    tsd = agent.target_critic.state_dict()
    q2, q0 = (hand_q(tsd, k, b["next_observations"], next_actions) for k in (2, 0))
    expected = b["rewards"].double() + 0.9 * b["masks"] * torch.minimum(q2, q0)
    if backup_entropy:
        expected = expected - 0.9 * b["masks"] * 0.5 * next_log_probs
    close(got, expected, precision)
    # The target reads the target critic, not the online one.
    online = agent.critic.state_dict()
    assert not torch.allclose(hand_q(online, 2, b["next_observations"], next_actions), q2)


@precision_param
def test_critic_step_loss_equals_hand_computation_on_the_drawn_subset(precision):
    agent = tiny_agent(backup_entropy=True, precision=precision)
    b = tiny_batch()
    next_actions = torch.tanh(torch.randn(6, ACT, generator=torch.Generator().manual_seed(6)))
    next_log_probs = torch.linspace(-1, 1, 6)
    members = torch.randperm(E, generator=generator_copy(agent))[:2]  # the subset the step will draw
    csd = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    tsd = {k: v.clone() for k, v in agent.target_critic.state_dict().items()}  # before its Polyak step

    loss = agent.critic_step(b["observations"], b["actions"], b["rewards"], b["masks"],
                             b["next_observations"], next_actions, next_log_probs)

    next_q = torch.stack([hand_q(tsd, int(k), b["next_observations"], next_actions) for k in members])
    y = b["rewards"].double() + 0.9 * b["masks"] * (next_q.min(0).values - 0.5 * next_log_probs)
    per_head = [((hand_q(csd, k, b["observations"], b["actions"]) - y) ** 2).mean() for k in range(E)]
    close(loss, torch.stack(per_head).mean(), precision)


def test_critic_loss_is_the_mean_over_heads_and_batch():
    q = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 6.0]])
    y = torch.tensor([1.0, 0.0, 3.0])
    # head 0: (0, 4, 0), head 1: (1, 0, 9) -> mean of the six squares
    assert critic_loss(q, y).item() == pytest.approx(14 / 6)


def test_subset_is_drawn_anew_each_step():
    agent = tiny_agent(num_critics=10, critic_subset=2)
    subsets = {tuple(sorted(agent.draw_subset().tolist())) for _ in range(20)}
    assert len(subsets) > 5
    assert all(len(set(s)) == 2 for s in subsets)  # K distinct heads
    assert tiny_agent(critic_subset=E).draw_subset() is None  # K = E: all heads, no indexing


# ------------------------------------------------------------------------------- actor, temperature
@precision_param
def test_actor_loss_equals_hand_computation_with_mean_over_all_heads(precision):
    agent = tiny_agent(precision=precision)
    obs = tiny_batch()["observations"]
    noise = torch.randn(6, ACT, generator=generator_copy(agent))  # the noise the actor will draw

    loss, entropy = agent.compute_actor_loss(obs)

    a, log_prob = hand_actor(agent.actor.state_dict(), obs, noise)
    csd = agent.critic.state_dict()
    q = torch.stack([hand_q(csd, k, obs, a) for k in range(E)])
    expected = (0.5 * log_prob - q.mean(0)).mean()
    close(loss, expected, precision)
    close(entropy, -log_prob.mean(), "no")  # the actor runs in float32 in either precision
    assert abs(expected - (0.5 * log_prob - q.min(0).values).mean()) > 1e-3  # the min would differ


def test_log_std_is_clipped_and_deterministic_action_is_tanh_mean():
    agent = tiny_agent()
    obs = tiny_batch()["observations"]
    with torch.no_grad():
        agent.actor.log_std.bias.copy_(torch.tensor([50.0, -50.0]))
        _, log_std = agent.actor.distribution_params(obs)
        mean, _ = agent.actor.distribution_params(obs)
    assert torch.all(log_std[:, 0] == 2.0) and torch.all(log_std[:, 1] == -20.0)
    np.testing.assert_allclose(agent.act(obs.numpy(), deterministic=True), torch.tanh(mean).numpy(), atol=1e-6)
    assert agent.act(obs[0].numpy()).shape == (ACT,)


def test_temperature_loss_and_its_direction():
    agent = tiny_agent()
    assert agent.target_entropy == -ACT / 2
    log_alpha = torch.tensor(math.log(0.5))
    assert temperature_loss(log_alpha, torch.tensor(3.0), -1.0).item() == pytest.approx(0.5 * 4.0)

    before = agent.alpha.item()
    agent.temperature_step(torch.tensor(agent.target_entropy - 1.0))  # too little entropy: raise alpha
    raised = agent.alpha.item()
    agent.temperature_step(torch.tensor(agent.target_entropy + 5.0))
    agent.temperature_step(torch.tensor(agent.target_entropy + 5.0))  # too much: lower it
    assert raised > before and agent.alpha.item() < raised


# ------------------------------------------------------------------------------- the update
def test_polyak_update_after_a_critic_step():
    agent = tiny_agent(tau=0.1)
    b = tiny_batch()
    old_target = [p.clone() for p in agent.target_critic.parameters()]
    agent.critic_step(b["observations"], b["actions"], b["rewards"], b["masks"], b["next_observations"],
                      b["actions"], torch.zeros(6))
    for old, new_target, online in zip(old_target, agent.target_critic.parameters(), agent.critic.parameters()):
        torch.testing.assert_close(new_target, 0.9 * old + 0.1 * online)
        assert not torch.equal(new_target, old)


def test_update_takes_G_critic_steps_then_one_actor_and_one_temperature_step():
    agent = tiny_agent(utd_ratio=3)
    batch = {k: torch.cat([v, v, v]) for k, v in tiny_batch().items()}
    metrics = agent.update(batch, return_metrics=True)

    def steps(opt):
        return {int(s["step"]) for s in opt.state.values()}

    assert steps(agent.critic_opt) == {3}
    assert steps(agent.actor_opt) == {1} and steps(agent.temperature_opt) == {1}
    assert set(metrics) >= {"critic_loss", "actor_loss", "temperature", "entropy"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in metrics.values())
    assert agent.update(batch) == {}  # no metrics, no sync, unless asked
    with pytest.raises(ValueError, match="batch_size"):
        agent.update(tiny_batch())


def test_reward_fn_at_update_time_equals_pre_shaped_rewards():
    def shape(obs, next_obs, rewards):  # e.g. a potential term gamma * V(s') - V(s)
        return rewards - 1.0 + 0.9 * next_obs[:, 0] - obs[:, 0]

    batch = {k: torch.cat([v, v]) for k, v in tiny_batch().items()}
    shaped = dict(batch, rewards=shape(batch["observations"], batch["next_observations"], batch["rewards"]))
    a, b, plain = (tiny_agent(utd_ratio=2) for _ in range(3))
    a.update(batch, reward_fn=shape)
    b.update(shaped)
    plain.update(batch)
    for pa, pb, pp in zip(a.critic.parameters(), b.critic.parameters(), plain.critic.parameters()):
        torch.testing.assert_close(pa, pb)
    assert not all(torch.equal(pa, pp) for pa, pp in zip(a.critic.parameters(), plain.critic.parameters()))


def per_member_reference(mlp: EnsembleMLP, x: torch.Tensor) -> torch.Tensor:
    """Each member on its own with plain autograd ops: the ensemble's expected output."""
    outs = []
    for k in range(mlp.num_members):
        h = x
        for lin, norm in zip(mlp.linears, mlp.norms):
            h = torch.nn.functional.layer_norm(h @ lin.weight[k] + lin.bias[k], (lin.weight.shape[-1],),
                                               eps=LAYER_NORM_EPS)
            h = torch.relu(h * norm.weight[k] + norm.bias[k])
        outs.append(h @ mlp.head.weight[k] + mlp.head.bias[k])
    return torch.stack(outs)


def random_mlp(dtype=torch.float32, hidden_dtype=None, members=5, dims=(7, (6, 3), 2)) -> EnsembleMLP:
    torch.manual_seed(0)
    mlp = EnsembleMLP(members, dims[0], dims[1], dims[2], hidden_dtype=hidden_dtype or dtype).to(dtype)
    with torch.no_grad():
        for p in mlp.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return mlp


def test_batched_ensemble_equals_each_member_alone():
    mlp = random_mlp()
    x = torch.randn(9, 7)
    expected = per_member_reference(mlp, x)
    torch.testing.assert_close(mlp(x), expected, rtol=1e-5, atol=1e-5)  # one input shared by all
    torch.testing.assert_close(mlp(x.expand(5, 9, 7)), expected, rtol=1e-5, atol=1e-5)  # one per member
    with torch.no_grad():  # a subset indexes the stacked weights (the target's path)
        torch.testing.assert_close(mlp(x, torch.tensor([3, 1])), expected[[3, 1]], rtol=1e-5, atol=1e-5)


def test_hand_written_backward_equals_autograd():
    mlp = random_mlp(torch.float64)
    x = torch.randn(9, 7, dtype=torch.float64, requires_grad=True)
    upstream = torch.randn(5, 9, 2, dtype=torch.float64)
    params = [x, *mlp.parameters()]
    got = torch.autograd.grad(mlp(x), params, upstream)
    expected = torch.autograd.grad(per_member_reference(mlp, x), params, upstream)
    for g, e in zip(got, expected):
        torch.testing.assert_close(g, e, rtol=1e-10, atol=1e-10)
    # With param_grads=False (the actor's loss) only the input gets a gradient.
    x.grad = None
    mlp(x, param_grads=False).backward(upstream)
    torch.testing.assert_close(x.grad, expected[0], rtol=1e-10, atol=1e-10)
    assert all(p.grad is None for p in mlp.parameters())


def test_bf16_hidden_layers_keep_input_and_output_precision():
    """bf16 hidden layers, yet inputs near 30 are not rounded to bf16's step there (0.125) and Q
    values near -100 are not rounded to bf16's step there (0.5)."""
    full = random_mlp(dims=(7, (64, 64), 1))
    half = random_mlp(hidden_dtype=torch.bfloat16, dims=(7, (64, 64), 1))
    with torch.no_grad():
        for m in (full, half):
            m.linears[0].bias.copy_(-30.0 * m.linears[0].weight.sum(1, keepdim=True))  # W (x - 30) + 0
            m.head.bias.fill_(-100.0)
    x = 30.0 + 0.05 * torch.randn(50, 7, generator=torch.Generator().manual_seed(0))
    q_full, q_half = full(x), half(x)
    spread = q_full.std(1)
    assert spread.min() > 0.1
    assert ((q_half - q_full).abs().amax(1) < 0.1 * spread).all()
    # Gradients agree in direction with the float32 computation.
    g = torch.randn_like(q_full)
    for a, b in zip(torch.autograd.grad(q_full, list(full.parameters()), g),
                    torch.autograd.grad(half(x), list(half.parameters()), g)):
        assert torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), dim=0) > 0.98


# ------------------------------------------------------------------------------- data
def test_symmetric_batches_are_half_offline_in_every_slice():
    n_off, n_on = 50, 30
    offline = OfflineData(observations=-np.arange(1, n_off + 1, dtype=np.float32)[:, None].repeat(OBS, 1),
                          actions=np.full((n_off, ACT), 2.0), rewards=np.zeros(n_off),
                          next_observations=np.zeros((n_off, OBS)),
                          terminals=(np.arange(n_off) % 5 == 0), seed=0)
    assert offline.actions.max() == pytest.approx(1 - 1e-5)  # prior actions clipped to +-(1 - 1e-5)
    online = ReplayBuffer(OBS, ACT, capacity=100, seed=0)
    for i in range(n_on):
        online.insert(np.full(OBS, i + 1.0), np.zeros(ACT), 0.0, np.zeros(OBS), terminated=(i % 3 == 0))

    batch = sample_symmetric(online, offline, batch_size=8, num_slices=5)
    assert batch["observations"].shape == (40, OBS)
    ids = batch["observations"][:, 0]
    for s in range(5):
        piece = ids[s * 8:(s + 1) * 8]
        assert int((piece < 0).sum()) == 4 and int((piece > 0).sum()) == 4
    off_rows, on_rows = ids < 0, ids > 0
    offline_index = (-ids[off_rows]).long() - 1
    np.testing.assert_array_equal(batch["masks"][off_rows].numpy(), (offline_index % 5 != 0).numpy())
    online_index = ids[on_rows].long() - 1
    np.testing.assert_array_equal(batch["masks"][on_rows].numpy(), (online_index % 3 != 0).numpy())


def test_online_mask_is_zero_on_terminals_only_not_on_time_limits():
    buffer = ReplayBuffer(obs_shape=4, action_dim=1, capacity=1000)
    outcomes = []
    for limit, policy in ((4, lambda t: t % 2), (500, lambda t: 1)):  # balanced: truncated; always push: falls
        env = gym.make("CartPole-v1", max_episode_steps=limit)
        obs, _ = env.reset(seed=0)
        for t in range(limit):
            next_obs, reward, terminated, truncated, _ = env.step(policy(t))
            buffer.insert(obs, [policy(t)], reward, next_obs, terminated)
            obs = next_obs
            if terminated or truncated:
                outcomes.append((terminated, truncated))
                break
    assert outcomes == [(False, True), (True, False)]
    masks = buffer.masks[: len(buffer)]
    assert masks[3] == 1.0  # the time-limit step still bootstraps
    assert masks[-1] == 0.0 and masks[:-1].min() == 1.0  # only the true terminal is cut


# ------------------------------------------------------------------------------- checkpoints, learning
def test_state_dict_round_trip_through_a_tensor_tree(tmp_path):
    from viva_lerobot.tensor_tree import load_tree, save_tree

    agent = tiny_agent(utd_ratio=2)
    batch = {k: torch.cat([v, v]) for k, v in tiny_batch().items()}
    agent.update(batch)
    save_tree(agent.state_dict(), tmp_path / "agent")
    restored = SACRLPD.from_state_dict(load_tree(tmp_path / "agent"))

    obs = tiny_batch()["observations"].numpy()
    np.testing.assert_array_equal(restored.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    agent.update(batch)  # optimiser moments and the generator come back too: the next update agrees
    restored.update(batch)
    for pa, pr in zip(agent.critic.parameters(), restored.critic.parameters()):
        torch.testing.assert_close(pa, pr)
    assert restored.alpha.item() == agent.alpha.item()


@pytest.mark.precision
@pytest.mark.parametrize("precision", ["no", "bf16", "auto"])
def test_learns_a_contextual_bandit(precision):
    """One-step task, reward -||a - s/2||^2: the deterministic action must approach s/2."""
    cfg = SACRLPDConfig(num_critics=2, critic_subset=2, hidden_dims=(64, 64), batch_size=128, lr=3e-3,
                        precision=precision, seed=0)
    agent = SACRLPD(2, 2, cfg)
    g = torch.Generator().manual_seed(0)
    test_obs = torch.rand(256, 2, generator=g) * 2 - 1
    initial_error = ((agent.act(test_obs.numpy(), True) - test_obs.numpy() / 2) ** 2).sum(1).mean()
    for _ in range(300):
        obs = torch.rand(128, 2, generator=g) * 2 - 1
        actions = torch.rand(128, 2, generator=g) * 2 - 1
        rewards = -((actions - obs / 2) ** 2).sum(1)
        agent.update({"observations": obs, "actions": actions, "rewards": rewards,
                      "next_observations": obs, "masks": torch.zeros(128)})
    error = ((agent.act(test_obs.numpy(), True) - test_obs.numpy() / 2) ** 2).sum(1).mean()
    assert error < 0.02 < initial_error
