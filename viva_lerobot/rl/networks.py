"""The SAC-RLPD networks: a batched critic ensemble and a tanh-squashed Gaussian actor.

The E critics are one computation: every layer keeps its weights stacked as (E, in, out) and
runs as one batched matmul, so adding members widens the matmuls instead of adding a Python
loop. `members=` picks a subset of heads by indexing the stacked weights, which is how the
target takes its min over a random subset without evaluating all E target critics.

For speed the ensemble's backward is written by hand (`_FusedEnsembleMLP`, checked against
autograd in the tests): it makes fewer passes over the (E, B, H) activations than autograd's
op-by-op backward, and skips weight gradients nobody asked for (the actor's loss). With
`hidden_dtype=torch.bfloat16` the inner layers use bf16 matmuls (AMX CPUs run them ~5x faster).
"""

from __future__ import annotations

import math
from itertools import pairwise

import torch
import torch.nn.functional as F
from torch import nn

from viva_lerobot.ops import batched_matvec, batched_matvec_t, member_layer_norm_backward

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # RLPD's code: the actor's log-std is clipped to [-20, 2]
LAYER_NORM_EPS = 1e-6  # flax's LayerNorm default, as in the reference code


# Weight initialisation of every Linear layer (biases start at zero):
# - "orthogonal" (gain sqrt 2): this toolkit's default, a DEPARTURE from the reference;
# - "xavier" (Glorot uniform): the reference code's `default_init` (rlpd/networks/mlp.py:
#   `nn.initializers.xavier_uniform`), `--agent.init=xavier`.
# Why the departure, measured (`tests/test_rl_runner.py::_easy`, SAC on the one-cell UMaze task, 2500 env
# steps, evaluation success at 500 / 1000 / ... / 2500 steps): orthogonal seeds 1, 2, 3: [1.0, 0.8, 0.5,
# 0.9, 1.0], [0.9, 0.3, 0.6, 0.5, 0.9], [1.0, 0.5, 0.3, 0.9, 0.8]; xavier seeds 0-3: 0.0 at every
# evaluation. With xavier the actor's initial mean is near 0 (|tanh(mean)| ~ 0.05), and in this budget the
# deterministic policy never leaves the start. Larger budgets may close the gap; not measured.
INITS = ("orthogonal", "xavier")


def init_matrices_(weight: torch.Tensor, init: str = "orthogonal") -> torch.Tensor:
    """Initialise each (in, out) matrix of a (stack of) weight(s) in place."""
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    with torch.no_grad():
        for matrix in weight.view(-1, *weight.shape[-2:]):
            if init == "orthogonal":
                nn.init.orthogonal_(matrix, gain=math.sqrt(2.0))
            else:
                nn.init.xavier_uniform_(matrix)
    return weight


def orthogonal_(weight: torch.Tensor, gain: float = math.sqrt(2.0)) -> torch.Tensor:
    """Orthogonal init (gain sqrt 2) for each (in, out) matrix."""
    with torch.no_grad():
        for matrix in weight.view(-1, *weight.shape[-2:]):
            nn.init.orthogonal_(matrix, gain=gain)
    return weight


class EnsembleLinear(nn.Module):
    """E independent Linear layers with weights stacked as (E, in, out)."""

    def __init__(self, num_members: int, in_features: int, out_features: int, init: str = "orthogonal"):
        super().__init__()
        self.weight = nn.Parameter(init_matrices_(torch.empty(num_members, in_features, out_features), init))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, out_features))


class EnsembleLayerNorm(nn.Module):
    """LayerNorm's scale and offset, one per member: (E, 1, features)."""

    def __init__(self, num_members: int, features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_members, 1, features))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, features))


def _norm_relu(h, ln_w, ln_b):
    """LayerNorm with a per-member scale and offset, then ReLU (RLPD, Ball et al. 2023: LayerNorm before the
    activation). Also returns the row statistics the backward needs."""
    normed, mean, rstd = torch.native_layer_norm(h, h.shape[-1:], None, None, LAYER_NORM_EPS)
    return torch.addcmul(ln_b, normed, ln_w).relu_(), mean, rstd


def _norm_relu_backward(grad_act, act, h, mean, rstd, ln_w, ln_b):
    """Gradients of `_norm_relu` (and of the Linear bias before it): d h, d b, d ln_w, d ln_b.
    LayerNorm's backward runs once per member with its own scale and offset (viva_lerobot/ops.py)."""
    grad_z = torch.ops.aten.threshold_backward(grad_act, act, 0)
    grad_h, grad_ln_w, grad_ln_b = member_layer_norm_backward(grad_z, h, mean, rstd, ln_w, ln_b)
    return grad_h, grad_h.sum(1, keepdim=True), grad_ln_w, grad_ln_b


def _ensemble_forward(x, params, hidden_dtype, save: bool = False):
    """The ensemble MLP on x: (B, in) shared by all members, or (E, B, in).

    params: [W (E, in, out), b, ln_w, ln_b] per hidden layer, then [W, b] of the output layer.
    The first and the output layer run in the weights' dtype, the layers between in
    hidden_dtype. Returns (out (E, B, out), what the hand-written backward needs when `save`)."""
    full = params[0].dtype
    num_hidden = (len(params) - 2) // 4
    act, saved = x, []
    for i in range(num_hidden):
        dtype = full if i == 0 else hidden_dtype
        weight, bias, ln_w, ln_b = (p.to(dtype) for p in params[4 * i:4 * i + 4])
        inp = act.to(dtype)
        inp = inp if inp.dim() == 3 else inp.expand(weight.shape[0], *inp.shape)
        h = torch.baddbmm(bias, inp, weight)
        act, mean, rstd = _norm_relu(h, ln_w, ln_b)
        if save:
            saved.append((inp, weight, h, mean, rstd, act, ln_w, ln_b))
    last = act.to(full)
    if params[-2].shape[-1] == 1:  # a Q output: one matrix-vector product per member (viva_lerobot/ops.py)
        out = batched_matvec(last, params[-2]) + params[-1]
    else:
        out = torch.baddbmm(params[-1], last, params[-2])
    if save:
        saved.append((last,))
    return out, saved


class _FusedEnsembleMLP(torch.autograd.Function):
    """The ensemble MLP with a hand-written backward: fewer passes over the (E, B, H)
    activations than autograd's op-by-op backward, every inner op in one dtype (no hidden
    casts), and no weight gradients computed when none are wanted."""

    @staticmethod
    def forward(ctx, x, hidden_dtype, *params):
        out, saved = _ensemble_forward(x, params, hidden_dtype, save=True)
        ctx.x_shape, ctx.num_hidden = x.shape, len(saved) - 1
        ctx.save_for_backward(*(t for layer in saved for t in layer), *params)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        per_layer = 8
        tensors = ctx.saved_tensors
        layers = [tensors[i * per_layer:(i + 1) * per_layer] for i in range(ctx.num_hidden)]
        last = tensors[ctx.num_hidden * per_layer]
        params = tensors[ctx.num_hidden * per_layer + 1:]
        wants = ctx.needs_input_grad[2:]  # one flag per param
        full = params[0].dtype
        grads: list[torch.Tensor | None] = [None] * len(params)

        # Output layer, in full precision: out = last @ W + b. With one output (a Q value) the products
        # are matrix-vector and outer products, run as such (viva_lerobot/ops.py).
        one_out = params[-2].shape[-1] == 1
        if wants[-2]:
            grads[-2] = batched_matvec_t(last, grad_out) if one_out else torch.bmm(last.transpose(1, 2), grad_out)
        grads[-1] = grad_out.sum(1, keepdim=True) if wants[-1] else None
        grad_act = grad_out * params[-2].transpose(1, 2) if one_out else torch.bmm(grad_out, params[-2].transpose(1, 2))
        grad_x = None
        for i in reversed(range(ctx.num_hidden)):
            inp, weight, h, mean, rstd, act, ln_w, ln_b = layers[i]
            grad_h, grad_b, grad_ln_w, grad_ln_b = _norm_relu_backward(
                grad_act.to(act.dtype), act, h, mean, rstd, ln_w, ln_b)
            grads[4 * i + 1: 4 * i + 4] = (grad_b.to(full), grad_ln_w.to(full), grad_ln_b.to(full))
            if wants[4 * i]:
                grads[4 * i] = torch.bmm(inp.transpose(1, 2), grad_h).to(full)
            if i > 0:
                grad_act = torch.bmm(grad_h, weight.transpose(1, 2))
            elif ctx.needs_input_grad[0]:
                grad_x = torch.bmm(grad_h, weight.transpose(1, 2))
                grad_x = grad_x.sum(0) if len(ctx.x_shape) == 2 else grad_x
        return grad_x, None, *(g if want else None for g, want in zip(grads, wants))


class EnsembleMLP(nn.Module):
    """E MLPs in one batched computation; hidden layers are Linear -> LayerNorm -> ReLU.

    `hidden_dtype=torch.bfloat16` runs the layers between the first and the output layer in
    bfloat16 (the weights stay float32 and get float32 gradients). The first layer stays float32
    so raw inputs keep their precision (bf16's step at a maze xy of 30 is 0.125), and so does the
    output layer so values far from 0 keep theirs (bf16's step at a Q of -100 is 0.5).
    """

    def __init__(self, num_members: int, in_dim: int, hidden_dims: tuple[int, ...], out_dim: int = 1,
                 hidden_dtype: torch.dtype = torch.float32, init: str = "orthogonal"):
        super().__init__()
        self.num_members = num_members
        self.hidden_dtype = hidden_dtype
        dims = (in_dim, *hidden_dims)
        self.linears = nn.ModuleList(EnsembleLinear(num_members, i, o, init) for i, o in pairwise(dims))
        self.norms = nn.ModuleList(EnsembleLayerNorm(num_members, o) for o in hidden_dims)
        self.head = EnsembleLinear(num_members, dims[-1], out_dim, init)

    def stacked_params(self) -> list[torch.Tensor]:
        params = []
        for linear, norm in zip(self.linears, self.norms):
            params += [linear.weight, linear.bias, norm.weight, norm.bias]
        return params + [self.head.weight, self.head.bias]

    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None,
                param_grads: bool = True) -> torch.Tensor:
        """(E, B, out) or (len(members), B, out); `members` indexes the stacked weights, so only
        the chosen heads are computed. `param_grads=False` keeps gradients off the weights (for
        the actor's loss, which trains only the actor through the critic)."""
        params = self.stacked_params()
        if members is not None:
            params = [p[members] for p in params]
        if not param_grads:
            params = [p.detach() for p in params]
        if torch.is_grad_enabled() and (x.requires_grad or any(p.requires_grad for p in params)):
            return _FusedEnsembleMLP.apply(x, self.hidden_dtype, *params)
        return _ensemble_forward(x, params, self.hidden_dtype)[0]


class CriticEnsemble(nn.Module):
    """E Q-networks on concat[s, a]; returns (E, B), or (len(members), B) for a subset."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dims: tuple[int, ...], num_members: int = 10,
                 hidden_dtype: torch.dtype = torch.float32, init: str = "orthogonal"):
        super().__init__()
        self.num_members = num_members
        self.mlp = EnsembleMLP(num_members, obs_dim + action_dim, hidden_dims, 1, hidden_dtype, init)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, members: torch.Tensor | None = None,
                param_grads: bool = True) -> torch.Tensor:
        return self.mlp(torch.cat([obs, actions], dim=-1), members, param_grads).squeeze(-1)


def squash_log_prob(pre_tanh: torch.Tensor, noise: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log pi(tanh(u)) for u = mean + std * noise: the Gaussian log-density minus log|d tanh/du|."""
    gaussian = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)
    # log(1 - tanh(u)^2) written stably as 2 * (log 2 - u - softplus(-2u)).
    log_det = 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))
    return (gaussian - log_det).sum(-1)


class TanhGaussianActor(nn.Module):
    """pi(a|s) = tanh(N(mean(s), std(s))); hidden layers Linear -> ReLU, no LayerNorm."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dims: tuple[int, ...], init: str = "orthogonal"):
        super().__init__()
        layers: list[nn.Module] = []
        for i, o in zip((obs_dim, *hidden_dims[:-1]), hidden_dims):
            layers += [nn.Linear(i, o), nn.ReLU()]
        self.trunk = nn.Sequential(*layers)
        self.mean = nn.Linear(hidden_dims[-1], action_dim)
        self.log_std = nn.Linear(hidden_dims[-1], action_dim)
        for module in self.modules():
            if isinstance(module, nn.Linear):
                init_matrices_(module.weight, init)
                nn.init.zeros_(module.bias)

    def distribution_params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.trunk(obs)
        log_std = self.log_std(features).clamp(LOG_STD_MIN, LOG_STD_MAX)
        return self.mean(features), log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action a = tanh(mean + std * eps) and its log-probability (B,)."""
        mean, log_std = self.distribution_params(obs)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        pre_tanh = mean + log_std.exp() * noise
        return torch.tanh(pre_tanh), squash_log_prob(pre_tanh, noise, log_std)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The evaluation action is tanh(mean), as in RLPD's code."""
        return torch.tanh(self.distribution_params(obs)[0])
