"""The ICVF loss and the Polyak target update (Ghosh et al. 2023), as the reference code `icvf_release`
computes them:

  q_k   = r(s, s+) + gamma * m(s+) * Vbar_k(s', s+, z)                       per head, no min
  adv   = r(s, z)  + gamma * m(z)  * min_k Vbar_k(s', z, z) - mean_k Vbar_k(s, z, z)
  w     = alpha if adv >= 0 else 1 - alpha                                    (sign of the INTENT advantage)
  loss  = sum_k mean_batch[ w * (q_k - V_k(s, s+, z))^2 ]
  theta_bar <- (1 - tau) * theta_bar + tau * theta                             every step

and, for a quasimetric value (`--model.type=quasimetric`), QRL's loss (Wang et al. 2023, as OGBench's
`impls/agents/qrl.py` computes it; `qrl_loss`):

  d_neg = d(s, g), g the outcome goals (random in OGBench's config); d_pos = d(s, s')
  L     = mean[100 softplus(5 - d_neg / 100)] + sg(lambda) * mean[relu(d_pos - 1)^2]
          + lambda * (eps - sg(mean[relu(d_pos - 1)^2])),   lambda = exp(log_lambda)

The first term pushes every pair apart (flattening past about 500 steps), the second keeps one step at most 1,
the third is the multiplier's dual ascent: lambda grows while the constraint is violated by more than eps.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from viva_lerobot.icvf.config import ICVFConfig
from viva_lerobot.icvf.model import ICVFValue

# The batch the loss reads (tensors on the model's device): observations and (B,) floats.
BATCH_KEYS = ("obs", "next_obs", "outcome", "intent",
              "reward_outcome", "mask_outcome", "reward_intent", "mask_intent")


def icvf_loss(
    online: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
    target: ICVFValue,
    batch: dict[str, torch.Tensor],
    cfg: ICVFConfig,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """`online(s, s+, z) -> (K, B)` is the trained model (possibly wrapped for data parallelism);
    `target` the Polyak-averaged copy. Returns the loss and detached metrics."""
    s, s_next, s_plus, z = batch["obs"], batch["next_obs"], batch["outcome"], batch["intent"]
    if cfg.no_intent:  # ablation: a constant intent
        z = torch.ones_like(z)
    gamma = cfg.discount

    with torch.no_grad():
        next_v_plus, next_v_zz, v_zz = (v.float() for v in target.target_values(s, s_next, s_plus, z))
        q = batch["reward_outcome"] + gamma * batch["mask_outcome"] * next_v_plus  # (K, B), no min
        adv = batch["reward_intent"] + gamma * batch["mask_intent"] * next_v_zz.min(0).values - v_zz.mean(0)
        if cfg.no_intent:
            adv = torch.zeros_like(adv)
        weight = torch.where(adv >= 0, cfg.expectile, 1.0 - cfg.expectile)

    v = online(s, s_plus, z).float()  # (K, B)
    loss = (weight * (q - v).pow(2)).mean(dim=1).sum()

    metrics = {
        "loss": loss.detach(),
        "v_mean": v.detach().mean(),
        "v_min": v.detach().min(),
        "v_max": v.detach().max(),
        "v_zz_mean": v_zz.mean(),
        "adv_mean": adv.mean(),
        "adv_abs_mean": adv.abs().mean(),
        "adv_pos_frac": (adv >= 0).float().mean(),  # the reference's "accept prob"
        "reward_mean": batch["reward_outcome"].mean(),
    }
    return loss, metrics


def qrl_loss(model, batch: dict[str, torch.Tensor], eps: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """QRL's loss for a quasimetric value `model` (an ICVFValue with QuasimetricHeads, possibly wrapped for data
    parallelism: it calls `model(s, g, g)` only through `distance`); see the module docstring."""
    import torch.nn.functional as F

    net = model.module if hasattr(model, "module") else model
    s, s_next, g = batch["obs"], batch["next_obs"], batch["outcome"]
    b = s.shape[0]
    e = net.embed(torch.cat([s, s_next, g]))
    lat = net.heads.latent(e)
    lat_s, lat_next, lat_g = lat.split(b)
    d_pos = net.heads.distance_of_latents(lat_s, lat_next)
    d_neg = net.heads.distance_of_latents(lat_s, lat_g)
    lam = net.heads.log_lambda.float().exp()
    d_neg_loss = (100.0 * F.softplus(5.0 - d_neg / 100.0)).mean()
    d_pos_loss = F.relu(d_pos - 1.0).pow(2).mean()
    loss = d_neg_loss + lam.detach() * d_pos_loss + lam * (eps - d_pos_loss.detach())
    metrics = {
        "loss": loss.detach(), "d_neg_loss": d_neg_loss.detach(), "d_pos_loss": d_pos_loss.detach(),
        "d_neg_mean": d_neg.detach().mean(), "d_pos_mean": d_pos.detach().mean(), "d_pos_max": d_pos.detach().max(),
        "lambda": lam.detach(), "v_mean": net.heads.value_of_distance(d_neg.detach()).mean(),
    }
    return loss, metrics


@torch.no_grad()
def polyak_update(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """theta_bar <- theta_bar + tau * (theta - theta_bar); buffers (normalisation) are copied."""
    target_params = list(target.parameters())
    online_params = list(online.parameters())
    torch._foreach_lerp_(target_params, online_params, tau)
    for tb, ob in zip(target.buffers(), online.buffers()):
        tb.copy_(ob)
