"""The roofline module (benchmarks/perf.py): its FLOP counts against hand computations, against
torch's own count (FlopCounterMode) of the real modules, and against torch's count of whole real
steps (the value trainer's update_step, SACRLPD.update), so a layer the count forgets, or a pass
the code does twice, shows up here."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

import perf
from viva_lerobot.icvf.config import (
    D4PGEncoderConfig,
    FourierEncoderConfig,
    ImpalaEncoderConfig,
    MLPEncoderConfig,
    MonolithicConfig,
    MultilinearConfig,
    OptimizerConfig,
    TrainConfig,
)
from viva_lerobot.icvf.model import EnsembleMLP as ValueEnsembleMLP
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.rl import SACRLPD, SACRLPDConfig
from viva_lerobot.rl.networks import CriticEnsemble, TanhGaussianActor
from viva_lerobot.rl.pixels import ConvTrunk, PixelConfig


def _mv_flops(matrix_shape, vector_shape, *args, **kwargs) -> int:
    return 2 * matrix_shape[0] * matrix_shape[1]


def _outer_product_flops(a_shape, b_shape, *args, **kwargs) -> int:
    """A broadcast multiply (..., m, 1) * (..., 1, n) is an outer product (viva_lerobot/ops.py: the output
    layer's input gradient); perf counts it as a product of inner size 1, 2 * m * n. Other multiplies: 0."""
    if not (isinstance(a_shape, torch.Size) and isinstance(b_shape, torch.Size)) or len(a_shape) < 2:
        return 0
    row_vector = len(b_shape) == 1 or (len(b_shape) == len(a_shape) and b_shape[-2] == 1)  # (n,): torch.outer's
    if a_shape[-1] == 1 and a_shape[-2] > 1 and row_vector and b_shape[-1] > 1:
        batch = max(a_shape[:-2].numel(), b_shape[:-2].numel())
        return 2 * batch * a_shape[-2] * b_shape[-1]
    return 0


def torch_flops(fn) -> int:
    """torch's own count, with formulas for the two products it has none for: matrix-vector (`mv`, the
    value and Q outputs) and outer products (their input gradients), viva_lerobot/ops.py."""
    counter = FlopCounterMode(display=False, custom_mapping={torch.ops.aten.mv: _mv_flops,
                                                               torch.ops.aten.mul: _outer_product_flops})
    with counter:
        fn()
    return counter.get_total_flops()


# --- hand computations ------------------------------------------------------------------------------


def test_icvf_state_step_flops_by_hand():
    # Monolithic, identity encoder, state 5, heads [8, 8] -> 1, K = 2, batch B = 4.
    model = ICVFValue(MonolithicConfig(hidden_dims=[8, 8], num_heads=2, obs_shape=[5]))
    # Per head and row, one forward: (15 * 8) + (8 * 8) + (8 * 1) = 192 multiply-adds (input 3 * 5 = 15).
    # target: 3B = 12 rows, forward only:                    2 * 2 heads * 12 * 192 = 9216
    # online: 4 rows forward 2 * 2 * 4 * 192 = 3072; weight gradients the same 3072;
    #         input gradients of layers 2 and 3 only (the first layer's input is data):
    #         2 * 2 * 4 * (8 * 8 + 8 * 1) = 1152
    assert perf.total_flops(perf.icvf_step_gemms(model, batch_size=4)) == 9216 + 3072 + 3072 + 1152


def test_rlpd_state_update_flops_by_hand():
    # State 3, action 2, hidden (4, 4), E = 3 critics, K = 1 target head, batch B = 5, UTD G = 2.
    agent = SACRLPD(3, 2, SACRLPDConfig(num_critics=3, critic_subset=1, hidden_dims=(4, 4), batch_size=5,
                                        utd_ratio=2, precision="no"))
    actor = 3 * 4 + 4 * 4 + 4 * 2 + 4 * 2  # trunk 3->4->4, mean 4->2, log_std 4->2: 44 per row
    critic = 5 * 4 + 4 * 4 + 4 * 1  # [s, a] = 5 -> 4 -> 4 -> 1: 40 per member and row
    next_actions = 2 * (2 * 5) * actor  # one pass on G * B = 10 rows: 880
    target = 2 * 1 * 5 * critic  # K = 1 head: 400
    online = 2 * 3 * 5 * critic * 2 + 2 * 3 * 5 * (4 * 4 + 4 * 1)  # fwd + dW, dx of layers 2-3: 2400 + 600
    actor_step = 2 * 5 * actor * 2 + 2 * 5 * (4 * 4 + 4 * 2 + 4 * 2)  # fwd + dW, dx but the first: 880 + 320
    critic_in_actor_step = 2 * 3 * 5 * critic + 2 * 3 * 5 * critic  # fwd + dx of every layer, no dW: 2400
    expected = next_actions + 2 * (target + online) + actor_step + critic_in_actor_step
    assert expected == 11280
    assert perf.total_flops(perf.rlpd_update_gemms(agent)) == expected


# --- one forward of the real modules against torch's count ------------------------------------------


def test_forward_counts_match_torch_on_the_real_modules():
    torch.manual_seed(0)
    rows = 7
    value_mlp = ValueEnsembleMLP(3, 11, [16, 16, 1])  # the value heads' ensemble, (K, B, in) batched matmuls
    assert torch_flops(lambda: value_mlp(torch.randn(rows, 11))) == perf.total_flops(perf.mlp(rows, [11, 16, 16, 1], 3))

    critics = CriticEnsemble(6, 2, (32, 32), num_members=4)  # the RL ensemble (its own fused forward)
    obs, act = torch.randn(rows, 6), torch.randn(rows, 2)
    with torch.no_grad():
        assert torch_flops(lambda: critics(obs, act)) == perf.total_flops(perf.mlp(rows, [8, 32, 32, 1], 4))
        members = torch.tensor([1, 3])
        assert torch_flops(lambda: critics(obs, act, members)) == perf.total_flops(perf.mlp(rows, [8, 32, 32, 1], 2))

    actor = TanhGaussianActor(6, 2, (32, 32))
    with torch.no_grad():
        expected = perf.mlp(rows, [6, 32, 32]) + perf.linear(rows, 32, 2) + perf.linear(rows, 32, 2)
        assert torch_flops(lambda: actor.sample(obs)) == perf.total_flops(expected)

    images = torch.randint(0, 256, (3, 36, 36, 3), dtype=torch.uint8)
    trunk = ConvTrunk((36, 36, 3), PixelConfig(channels=[8, 16]))
    by_hand = perf.conv(3, 3, 8, (3, 3), (17, 17)) + perf.conv(3, 8, 16, (3, 3), (8, 8))  # valid, stride 2
    assert perf.total_flops(perf.module_gemms(trunk, images[:1], 3, backward=False)) == perf.total_flops(by_hand)
    with torch.no_grad():
        assert torch_flops(lambda: trunk(images)) == perf.total_flops(by_hand)


def test_conv_backward_counts_match_torch():
    trunk = ConvTrunk((20, 20, 3), PixelConfig(channels=[4, 8]))
    images = torch.randint(0, 256, (2, 20, 20, 3), dtype=torch.uint8)
    # forward, weight gradients of both convs, the input gradient of the second only (the first reads data)
    expected = perf.total_flops(perf.module_gemms(trunk, images[:1], 2, backward=True))
    assert torch_flops(lambda: trunk(images).sum().backward()) == expected


# --- whole real steps against torch's count ------------------------------------------------------------


def _icvf_step(model_cfg, obs_shape, batch: int, image: bool):
    from accelerate import Accelerator
    from accelerate.state import AcceleratorState

    from viva_lerobot.icvf.trainer import make_optimizer, update_step

    cfg = TrainConfig(model=model_cfg, optimizer=OptimizerConfig(batch_size=batch), output_dir="unused",
                      mixed_precision="no", tracker="none")
    torch.manual_seed(0)
    model = ICVFValue(dataclasses.replace(model_cfg, obs_key="observation.image" if image else "observation.state",
                                          obs_shape=list(obs_shape)))
    target = copy.deepcopy(model).requires_grad_(False)
    AcceleratorState._reset_state()
    accelerator = Accelerator(mixed_precision="no", cpu=True)
    optimizer = make_optimizer(model, cfg)
    model, optimizer = accelerator.prepare(model, optimizer)

    def obs():
        if image:
            return torch.randint(0, 256, (batch, *obs_shape), dtype=torch.uint8)
        return torch.randn(batch, *obs_shape)

    data = {"obs": obs(), "next_obs": obs(), "outcome": obs(), "intent": obs(),
            **{k: torch.rand(batch) for k in ("reward_outcome", "mask_outcome", "reward_intent", "mask_intent")}}
    return accelerator.unwrap_model(model), lambda: update_step(accelerator, model, target, optimizer, data, cfg)


@pytest.mark.parametrize("name, model_cfg, obs_shape, image", [
    ("monolithic-identity", MonolithicConfig(hidden_dims=[16, 16], num_heads=2), (5,), False),
    ("multilinear-mlp", MultilinearConfig(encoder=MLPEncoderConfig(hidden_dims=[12]), hidden_dims=[8, 8],
                                          num_heads=3), (5,), False),
    ("monolithic-fourier", MonolithicConfig(encoder=FourierEncoderConfig(num_features=6, dims=2),
                                            hidden_dims=[8], num_heads=2), (4,), False),
    ("monolithic-impala", MonolithicConfig(encoder=ImpalaEncoderConfig(channels=[4, 8], num_blocks=1),
                                           hidden_dims=[8], num_heads=2), (16, 16, 3), True),
    ("multilinear-d4pg", MultilinearConfig(encoder=D4PGEncoderConfig(channels=[4, 8], latent_dim=6),
                                           hidden_dims=[8], num_heads=2), (16, 16, 3), True),
])
def test_icvf_step_count_matches_torch_on_a_real_step(name, model_cfg, obs_shape, image):
    model, step = _icvf_step(model_cfg, obs_shape, batch=4, image=image)
    assert torch_flops(step) == perf.total_flops(perf.icvf_step_gemms(model, 4)), name


@pytest.mark.parametrize("pixels", [False, True])
def test_rlpd_update_count_matches_torch_on_a_real_update(pixels):
    gen = torch.Generator().manual_seed(0)
    if pixels:
        cfg = SACRLPDConfig.pixels_cog(precision="no", batch_size=4, utd_ratio=2, num_critics=3, critic_subset=2,
                                       hidden_dims=(16, 16), pixels=PixelConfig(channels=[4, 8], latent_dim=6))
        shape, obs = (20, 20, 3), lambda n: torch.randint(0, 256, (n, 20, 20, 3), dtype=torch.uint8, generator=gen)
        agent = SACRLPD(shape, 2, cfg)
    else:
        cfg = SACRLPDConfig.antmaze(precision="no", batch_size=4, utd_ratio=3, num_critics=5, hidden_dims=(16, 16))
        obs = lambda n: torch.randn(n, 7, generator=gen)
        agent = SACRLPD(7, 2, cfg)
    n = cfg.batch_size * cfg.utd_ratio
    batch = {"observations": obs(n), "actions": torch.rand(n, 2, generator=gen) * 2 - 1, "rewards": torch.zeros(n),
             "next_observations": obs(n), "masks": torch.ones(n)}
    assert torch_flops(lambda: agent.update(batch)) == perf.total_flops(perf.rlpd_update_gemms(agent))


# --- the bench ----------------------------------------------------------------------------------------


def test_gemm_bench_runs_exactly_the_listed_products():
    gemms = perf.mlp(6, [5, 9, 1], 3, backward=True) + perf.conv(2, 3, 4, (3, 3), (5, 5))
    bench = perf.GemmBench(gemms)
    assert bench.flops == perf.total_flops(gemms)
    assert torch_flops(bench) == bench.flops
    figures = perf.roofline_figures(step_seconds=2.0, gemm_seconds=0.5, flops=4_000_000_000)
    assert figures["roofline_fraction"] == 0.25
    assert figures["achieved_gflops"] == 2.0 and figures["roofline_gflops"] == 8.0
    with pytest.raises(ValueError, match="no matrix products"):
        perf.GemmBench([])


def test_cpu_report_names_the_cpu_and_its_flags():
    from viva_lerobot.precision import cpu_info

    report = perf.cpu_report()
    name, flags = cpu_info()
    assert report["cpu"] == name
    assert set(report["cpu_flags"]) == {f for f in perf.SPEED_FLAGS if f in flags}
    assert report["torch_threads"] == torch.get_num_threads()
