"""The ICVF loss against a hand computation in float64 numpy, and the Polyak update."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.special import erf

from viva_lerobot.features import OBS_STATE
from viva_lerobot.icvf.config import ICVFConfig, MonolithicConfig
from viva_lerobot.icvf.loss import icvf_loss, polyak_update
from viva_lerobot.icvf.model import ICVFValue

OBS_DIM, HIDDEN, BATCH = 3, [5, 4], 6


def _randomized_model(seed: int, value_offset: float = 0.0) -> ICVFValue:
    """A small monolithic value whose every parameter and buffer is a random, non-default number."""
    torch.manual_seed(seed)
    model = ICVFValue(MonolithicConfig(obs_key=OBS_STATE, obs_shape=[OBS_DIM], hidden_dims=HIDDEN))
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn_like(p) * 0.7)
        model.heads.mlp.linears[-1].bias += value_offset
        model.set_normalization(torch.randn(OBS_DIM), torch.rand(OBS_DIM) + 0.5)
    return model


def _numpy_value(model: ICVFValue, s, g, z) -> np.ndarray:
    """V_k(s, g, z) of every head, written out with numpy: Dense -> GELU(erf) -> LayerNorm(eps 1e-6)."""
    sd = {k: v.detach().double().numpy() for k, v in model.state_dict().items()}
    norm = lambda x: (x - sd["obs_mean"]) / sd["obs_std"]
    x0 = np.concatenate([norm(s), norm(g), norm(z)], axis=-1)
    n_layers = len(HIDDEN) + 1
    out = []
    for k in range(model.config.num_heads):
        x = x0
        for layer in range(n_layers):
            x = x @ sd[f"heads.mlp.linears.{layer}.weight"][k] + sd[f"heads.mlp.linears.{layer}.bias"][k]
            if layer < n_layers - 1:
                x = 0.5 * x * (1.0 + erf(x / np.sqrt(2.0)))
                mu, var = x.mean(-1, keepdims=True), x.var(-1, keepdims=True)
                x = (x - mu) / np.sqrt(var + 1e-6)
                x = x * sd[f"heads.mlp.norms.{layer}.weight"][k] + sd[f"heads.mlp.norms.{layer}.bias"][k]
        out.append(x[:, 0])
    return np.stack(out)


def _batch(seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.randn(BATCH, OBS_DIM, generator=g) for k in ("obs", "next_obs", "outcome", "intent")}
    # Mix successes and failures: rows 0 and 3 reach the outcome, rows 1, 2, 3 and 5 the intent.
    success_outcome = torch.tensor([1, 0, 0, 1, 0, 0], dtype=torch.float32)
    success_intent = torch.tensor([0, 1, 1, 1, 0, 1], dtype=torch.float32)
    return {
        **obs,
        "reward_outcome": success_outcome - 1.0,
        "mask_outcome": 1.0 - success_outcome,
        "reward_intent": success_intent - 1.0,
        "mask_intent": 1.0 - success_intent,
    }


def _hand_loss(online, target, batch, cfg: ICVFConfig):
    b = {k: v.double().numpy() for k, v in batch.items()}
    s, s_next, s_plus, z = b["obs"], b["next_obs"], b["outcome"], b["intent"]
    if cfg.no_intent:
        z = np.ones_like(z)
    gamma, alpha = cfg.discount, cfg.expectile
    q = b["reward_outcome"] + gamma * b["mask_outcome"] * _numpy_value(target, s_next, s_plus, z)
    adv = (b["reward_intent"] + gamma * b["mask_intent"] * _numpy_value(target, s_next, z, z).min(0)
           - _numpy_value(target, s, z, z).mean(0))
    if cfg.no_intent:
        adv = np.zeros_like(adv)
    w = np.where(adv >= 0, alpha, 1 - alpha)
    v = _numpy_value(online, s, s_plus, z)
    loss = sum(np.mean(w * (q[k] - v[k]) ** 2) for k in range(len(v)))
    return loss, adv, v


def test_loss_equals_hand_computation():
    online, target = _randomized_model(0), _randomized_model(1, value_offset=-1.5)
    batch = _batch(2)
    cfg = ICVFConfig(discount=0.9, expectile=0.8)
    expected, adv, v = _hand_loss(online, target, batch, cfg)
    # The batch exercises both expectile weights.
    assert 0 < (adv >= 0).sum() < BATCH

    loss, metrics = icvf_loss(online, target, batch, cfg)
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    assert metrics["adv_mean"].item() == pytest.approx(adv.mean(), rel=1e-5, abs=1e-6)
    assert metrics["adv_pos_frac"].item() == pytest.approx((adv >= 0).mean())
    assert metrics["v_mean"].item() == pytest.approx(v.mean(), rel=1e-5, abs=1e-6)

    # Gradients reach the online parameters only; the target is a constant of the loss.
    loss.backward()
    assert all(p.grad is not None for p in online.parameters())
    assert all(p.grad is None for p in target.parameters())


def test_weight_comes_from_the_intent_advantage_not_the_td_error():
    online, target = _randomized_model(0), _randomized_model(1, value_offset=-1.5)
    batch = _batch(2)
    loss_08 = icvf_loss(online, target, batch, ICVFConfig(discount=0.9, expectile=0.8))[0].item()
    loss_02 = icvf_loss(online, target, batch, ICVFConfig(discount=0.9, expectile=0.2))[0].item()
    # Swapping alpha <-> 1 - alpha changes the loss unless all weights were equal.
    assert loss_08 != pytest.approx(loss_02)
    assert loss_08 == pytest.approx(_hand_loss(online, target, batch, ICVFConfig(discount=0.9, expectile=0.8))[0],
                                    rel=1e-5)


def test_no_intent_ablation_equals_hand_computation():
    online, target = _randomized_model(3), _randomized_model(4, value_offset=-1.5)
    batch = _batch(5)
    cfg = ICVFConfig(discount=0.95, expectile=0.9, no_intent=True)
    expected, _, _ = _hand_loss(online, target, batch, cfg)
    loss, metrics = icvf_loss(online, target, batch, cfg)
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    assert metrics["adv_pos_frac"].item() == 1.0  # adv = 0: every sample has weight alpha


def test_polyak_update_moves_target_by_tau_and_copies_buffers():
    online, target = _randomized_model(0), _randomized_model(1, value_offset=-1.5)
    before = {k: v.clone() for k, v in target.state_dict().items()}
    polyak_update(target, online, tau=0.25)
    online_sd = online.state_dict()
    for name, _ in target.named_parameters():
        torch.testing.assert_close(target.state_dict()[name], 0.75 * before[name] + 0.25 * online_sd[name])
    for name, _ in target.named_buffers():
        torch.testing.assert_close(target.state_dict()[name], online_sd[name])
