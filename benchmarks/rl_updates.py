"""Agent updates per second: this project's SAC-RLPD against lerobot 0.6.1's own `SACAlgorithm`.

Both run in this one process on the same random batches (no environment, no data loading), with
RLPD's antmaze configuration (Ball et al. 2023): 10 critics, UTD 20, hidden (256, 256, 256), batch 256,
state 29, action 8, a target min over 1 sampled critic, no backup entropy. One "update" is one
env step's worth of learning: 20 critic steps, then one actor and one temperature step.

    python benchmarks/rl_updates.py                 # float32, and bf16 where the hardware has it
    python benchmarks/rl_updates.py --rounds 3 --bf16=skip   # or --bf16=force to time emulated bf16 too
    python benchmarks/rl_updates.py --pixels 48 --rounds 3   # DrQ-RLPD with the COG/Franka table, 48x48 images

`--pixels N` times this project's pixel agent (`SACRLPDConfig.pixels_cog()`: conv trunk
32-64-128-256, latent 50, 2 critics, UTD 1, (256, 256), batch 256, random shifts) on random uint8
NxN images and 8-dim actions, against lerobot's SACAlgorithm with its own trained image encoder at
the closest settings (`make_lerobot_pixels`), in alternating rounds: what one env step of image RL
costs in learning.

Both modes also print `roofline_fraction` (benchmarks/perf.py): this project's update against its
own matrix products alone (the shapes counted from the agent: next actions, per critic step the
target heads and the ensemble's forward and backward, the actor step; conv layers as im2col
products), run back to back in the same process and threads, timed in alternating rounds. 1.0
would be an update doing nothing but its matmuls at the rate the matmul library reaches on those
shapes. Products in float32, and in bf16 where `precision auto` picks bf16; the line carries the
CPU's name and flags.

    python benchmarks/rl_updates.py --threads 1 --rounds 3 --roofline_rounds 3
    python benchmarks/rl_updates.py --device cuda   # the default where a GPU is present (bf16 where native)

The implementations are timed in alternating rounds (a few updates of each, repeated), so a
shared machine's changing load falls on all of them alike.

The JSON line's `viva_updates_per_s` and `speedup` are for float32; `viva_bf16_updates_per_s` and
`speedup_bf16` report bf16 hidden layers, measured only where the CPU or GPU has bf16 arithmetic
(`viva_lerobot.precision`; elsewhere bf16 is emulated and many times slower, and the line says why
it was skipped).

lerobot's SAC cannot be configured to be exactly the same network; the differences left are:
- it puts a state encoder (Linear -> LayerNorm -> tanh, shared by actor and critics) in front of
  both; its width (`latent_dim`) is set to the state dim so the critics' inputs have the same width;
- its MLP layers use SiLU (not configurable through `CriticNetworkConfig`) and its actor MLP has
  LayerNorm too;
- it clips gradient norms (`grad_clip_norm`, always on; left at its default 40);
- its actor loss uses the min over heads and its temperature step runs the actor once more;
- it evaluates all 10 target critics and then keeps the sampled one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from itertools import cycle

import torch

import perf
from viva_lerobot.rl import SACRLPD, SACRLPDConfig

STATE_DIM, ACTION_DIM = 29, 8  # antmaze
NUM_CRITICS, UTD, HIDDEN, BATCH, SUBSET = 10, 20, (256, 256, 256), 256, 1


def random_batch(n: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    return {
        "observations": torch.randn(n, STATE_DIM, generator=generator),
        "actions": torch.rand(n, ACTION_DIM, generator=generator) * 2 - 1,
        "rewards": -torch.ones(n),
        "next_observations": torch.randn(n, STATE_DIM, generator=generator),
        "masks": (torch.rand(n, generator=generator) > 0.01).float(),
    }


def make_viva(batches: list[dict], bf16: bool, device: str = "cpu"):
    """This project's agent and a no-argument callable doing one update of it on the next batch."""
    cfg = SACRLPDConfig.antmaze(num_critics=NUM_CRITICS, utd_ratio=UTD, hidden_dims=HIDDEN, batch_size=BATCH,
                                critic_subset=SUBSET, backup_entropy=False, precision="bf16" if bf16 else "no")
    agent = SACRLPD(STATE_DIM, ACTION_DIM, cfg, device=device)
    stream = cycle(batches)
    return agent, lambda: agent.update(next(stream))


def roofline(agent, step, rounds: int, seconds: float) -> dict:
    """The update against its own matrix products (benchmarks/perf.py), in the agent's precision. A bf16
    agent keeps its critics' first and output layers and the actor in float32; its fraction is taken
    against all products in bf16, the faster bound."""
    dtype = torch.bfloat16 if agent.precision.is_bf16 else torch.float32
    return perf.measure_roofline(step, perf.rlpd_update_gemms(agent), step_dtype=dtype, device=agent.device,
                                 rounds=rounds, seconds_per_round=seconds, warmup=1)


def make_lerobot_sac(device: str = "cpu"):
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.gaussian_actor.configuration_gaussian_actor import (
        ActorNetworkConfig,
        CriticNetworkConfig,
        GaussianActorConfig,
    )
    from lerobot.policies.gaussian_actor.modeling_gaussian_actor import GaussianActorPolicy
    from lerobot.rl.algorithms.sac.configuration_sac import SACAlgorithmConfig
    from lerobot.rl.algorithms.sac.sac_algorithm import SACAlgorithm
    from lerobot.utils.constants import ACTION, OBS_STATE

    policy_cfg = GaussianActorConfig(
        input_features={OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))},
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        device=device,
        latent_dim=STATE_DIM,  # its state encoder's width: the critics see [29 + 8] as in RLPD
        actor_network_kwargs=ActorNetworkConfig(hidden_dims=list(HIDDEN)),
    )
    algo_cfg = SACAlgorithmConfig(
        policy_config=policy_cfg,
        num_critics=NUM_CRITICS,
        num_subsample_critics=SUBSET,
        utd_ratio=UTD,
        use_backup_entropy=False,
        critic_network_kwargs=CriticNetworkConfig(hidden_dims=list(HIDDEN)),
        discount=0.99,
        critic_target_update_weight=0.005,
        temperature_init=1.0,
    )
    algo = SACAlgorithm(GaussianActorPolicy(policy_cfg).to(device), algo_cfg)
    algo.make_optimizers_and_scheduler()
    return algo, OBS_STATE, ACTION


def make_lerobot(batches: list[dict], device: str = "cpu"):
    """The same for lerobot's SAC, which pulls utd_ratio batches of 256 from an iterator."""
    algo, obs_key, action_key = make_lerobot_sac(device)
    slices = [
        {
            "state": {obs_key: b["observations"][i * BATCH:(i + 1) * BATCH]},
            action_key: b["actions"][i * BATCH:(i + 1) * BATCH],
            "reward": b["rewards"][i * BATCH:(i + 1) * BATCH],
            "next_state": {obs_key: b["next_observations"][i * BATCH:(i + 1) * BATCH]},
            "done": 1.0 - b["masks"][i * BATCH:(i + 1) * BATCH],
        }
        for b in batches for i in range(UTD)
    ]
    stream = cycle(slices)
    return lambda: algo.update(stream)


def interleaved_rates(steps: dict, per_round: dict, rounds: int, warmup: int, device: str = "cpu"
                      ) -> dict[str, float]:
    """Updates per second of each callable, timed in alternating rounds so that every
    implementation sees the same share of a shared machine's load (on a GPU, each round ends with a
    synchronisation, so queued work is counted)."""
    sync = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    for name, step in steps.items():
        for _ in range(warmup):
            step()
    sync()
    spent = dict.fromkeys(steps, 0.0)
    for _ in range(rounds):
        for name, step in steps.items():
            start = time.perf_counter()
            for _ in range(per_round[name]):
                step()
            sync()
            spent[name] += time.perf_counter() - start
    return {name: rounds * per_round[name] / spent[name] for name in steps}


def make_lerobot_pixels(size: int, batches: list[dict], device: str = "cpu"):
    """lerobot's SACAlgorithm on the same images, at the closest settings it offers: its default conv
    encoder (4 layers of 32 channels, kernels 7-5-3-3, stride 2: it has no per-layer widths), TRAINED
    (freeze_vision_encoder=False, as DrQ trains its trunk), shared by actor and critics, latent 50;
    2 critics, UTD 1, (256, 256), backup entropy, init temperature 0.1, batch 256. It takes float
    images in [0, 1], channels first (its preprocessor's output), so they are converted once here."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.gaussian_actor.configuration_gaussian_actor import (
        ActorNetworkConfig,
        CriticNetworkConfig,
        GaussianActorConfig,
    )
    from lerobot.policies.gaussian_actor.modeling_gaussian_actor import GaussianActorPolicy
    from lerobot.rl.algorithms.sac.configuration_sac import SACAlgorithmConfig
    from lerobot.rl.algorithms.sac.sac_algorithm import SACAlgorithm
    from lerobot.utils.constants import ACTION, OBS_IMAGE

    policy_cfg = GaussianActorConfig(
        input_features={OBS_IMAGE: PolicyFeature(type=FeatureType.VISUAL, shape=(3, size, size))},
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        device=device, latent_dim=50, freeze_vision_encoder=False,
        actor_network_kwargs=ActorNetworkConfig(hidden_dims=[256, 256]),
    )
    algo_cfg = SACAlgorithmConfig(
        policy_config=policy_cfg, num_critics=2, utd_ratio=1, use_backup_entropy=True,
        critic_network_kwargs=CriticNetworkConfig(hidden_dims=[256, 256]), discount=0.99,
        critic_target_update_weight=0.005, temperature_init=0.1,
    )
    algo = SACAlgorithm(GaussianActorPolicy(policy_cfg).to(device), algo_cfg)
    algo.make_optimizers_and_scheduler()
    chw = lambda x: x.permute(0, 3, 1, 2).float().div(255)  # noqa: E731
    converted = [{"state": {OBS_IMAGE: chw(b["observations"])}, ACTION: b["actions"], "reward": b["rewards"],
                  "next_state": {OBS_IMAGE: chw(b["next_observations"])}, "done": 1.0 - b["masks"]} for b in batches]
    stream = cycle(converted)
    return lambda: algo.update(stream)


def pixel_rate(size: int, rounds: int, per_round: int, warmup: int, roofline_rounds: int,
               roofline_seconds: float, device: str = "cpu") -> dict:
    cfg = SACRLPDConfig.pixels_cog(precision="no")
    agent = SACRLPD((size, size, 3), ACTION_DIM, cfg, device=device)
    gen = torch.Generator().manual_seed(0)
    n = cfg.batch_size * cfg.utd_ratio
    image = lambda: torch.randint(0, 256, (n, size, size, 3), dtype=torch.uint8, generator=gen)
    batches = [{"observations": image(), "actions": torch.rand(n, ACTION_DIM, generator=gen) * 2 - 1,
                "rewards": torch.zeros(n), "next_observations": image(), "masks": torch.ones(n)} for _ in range(2)]
    batches = [{k: v.to(device) for k, v in b.items()} for b in batches]
    stream = cycle(batches)
    step = lambda: agent.update(next(stream))
    lerobot = make_lerobot_pixels(size, batches, device)
    rate = interleaved_rates({"pixels": step, "lerobot": lerobot}, {"pixels": per_round, "lerobot": per_round},
                             rounds, warmup, device)
    figures = roofline(agent, step, roofline_rounds, roofline_seconds)
    return {"viva_pixel_updates_per_s": round(rate["pixels"], 3),
            "lerobot_pixel_updates_per_s": round(rate["lerobot"], 3),
            "speedup_pixels": round(rate["pixels"] / rate["lerobot"], 2), "image": f"{size}x{size}x3",
            "roofline_fraction": figures["roofline_fraction"], "roofline": figures,
            "config": {"num_critics": cfg.num_critics, "utd_ratio": cfg.utd_ratio, "hidden_dims": list(cfg.hidden_dims),
                       "batch_size": cfg.batch_size, "channels": list(cfg.pixels.channels),
                       "latent_dim": cfg.pixels.latent_dim, "rounds": rounds, "updates_per_round": per_round}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--viva-per-round", type=int, default=4, help="updates of this project's agent per round")
    parser.add_argument("--lerobot-per-round", type=int, default=1, help="updates of lerobot's SAC per round")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--bf16", choices=["auto", "skip", "force"], default="auto",
                        help="auto: time bf16 only where the hardware has it; force: also where it is emulated")
    parser.add_argument("--pixels", type=int, default=0, help="image side: time the pixel agent alone (0: off)")
    parser.add_argument("--roofline_rounds", type=int, default=5, help="alternating rounds of update and products")
    parser.add_argument("--roofline_seconds", type=float, default=1.0, help="seconds per round and callable")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu",
                        help="where both agents and the batches live (default: the GPU when there is one)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = args.device
    if args.pixels:
        load_start = round(os.getloadavg()[0], 2)
        result = pixel_rate(args.pixels, args.rounds, max(1, args.viva_per_round // 4), args.warmup,
                            args.roofline_rounds, args.roofline_seconds, device)
        result |= {**perf.cpu_report(), "device": device, "threads": args.threads, "load_avg_1min_start": load_start}
        print(json.dumps(result))
        return

    gen = torch.Generator().manual_seed(0)
    batches = [{k: v.to(device) for k, v in random_batch(BATCH * UTD, gen).items()} for _ in range(4)]
    from viva_lerobot.precision import resolve

    load_start = round(os.getloadavg()[0], 2)
    agents = {"viva": make_viva(batches, bf16=False, device=device)}
    auto = resolve("auto", device)
    if args.bf16 == "force" or (args.bf16 == "auto" and auto.is_bf16):
        agents["viva_bf16"] = make_viva(batches, bf16=True, device=device)
    steps = {"lerobot": make_lerobot(batches, device), **{name: step for name, (_, step) in agents.items()}}
    per_round = {name: args.lerobot_per_round if name == "lerobot" else args.viva_per_round for name in steps}
    rates = interleaved_rates(steps, per_round, args.rounds, args.warmup, device)

    result = {"viva_updates_per_s": round(rates["viva"], 3), "lerobot_updates_per_s": round(rates["lerobot"], 3),
              "speedup": round(rates["viva"] / rates["lerobot"], 2)}
    if "viva_bf16" in rates:
        result |= {"viva_bf16_updates_per_s": round(rates["viva_bf16"], 3),
                   "speedup_bf16": round(rates["viva_bf16"] / rates["lerobot"], 2)}
    else:
        result["bf16_skipped"] = auto.reason if args.bf16 == "auto" else "--bf16=skip"
    figures = roofline(*agents["viva"], args.roofline_rounds, args.roofline_seconds)
    result |= {"roofline_fraction": figures["roofline_fraction"], "roofline": figures}
    if "viva_bf16" in agents and auto.is_bf16:  # emulated bf16 (--bf16=force) has no roofline worth quoting
        figures = roofline(*agents["viva_bf16"], args.roofline_rounds, args.roofline_seconds)
        result |= {"roofline_fraction_bf16": figures["roofline_fraction"], "roofline_bf16": figures}
    result |= perf.cpu_report()
    result["device"] = device
    result["load_avg_1min_start"] = load_start
    result["config"] = {
        "num_critics": NUM_CRITICS, "utd_ratio": UTD, "hidden_dims": list(HIDDEN), "batch_size": BATCH,
        "state_dim": STATE_DIM, "action_dim": ACTION_DIM, "critic_subset": SUBSET, "backup_entropy": False,
        "threads": args.threads, "rounds": args.rounds, "updates_per_round": per_round,
        "torch": torch.__version__, "machine": platform.machine(), "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
