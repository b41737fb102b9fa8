"""`viva-eval-policy`: evaluate an agent saved by `viva-rl` alone, as the run's final evaluation did.

    viva-eval-policy --policy.path=outputs/rl/viva0/agent_final [--eval_episodes=N] [--seed=S] [--output_dir=D]
    viva-eval-policy --policy.path=... --trace_dir=D     # and one episode step by step (D/trace.json, D/episode.mp4)

`--policy.path` is a folder in the hub's format (`<output_dir>/agent_final`) or a hub repo id. The task,
what the agent reads and the evaluation schedule come from the run's config saved with the agent:
by default `eval_episodes` deterministic episodes seeded from 10_000 + steps, the run's own final
evaluation, so the numbers are the run's (`metrics.json`: final_success, final_return). Prints one line
and, with `--output_dir`, writes `eval_metrics.json` there. `--trace_dir` also runs that evaluation's first
episode again and writes it step by step (`viva_lerobot.rl.saved_agent.trace_policy`): each step's reward and the
env's info numbers (Franka Kitchen: task_error), V(s_t, g) for a viva agent, and where the env renders, an mp4
of the frames beside that V curve.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from viva_lerobot.device import resolve_device
from viva_lerobot.errors import VivaError
from viva_lerobot.scripts import cli


@dataclass
class PolicyPathConfig:
    path: str | None = None  # a folder written by viva-rl (<output_dir>/agent_final; the run folder means it) or a hub id

    def __post_init__(self):
        from viva_lerobot.refs import run_folder_child

        self.path = run_folder_child(self.path, "agent_final", "config.json", "--policy.path")


@dataclass
class EvalPolicyConfig:
    policy: PolicyPathConfig = field(default_factory=PolicyPathConfig)
    eval_episodes: int | None = None  # default: the run's eval_episodes
    seed: int | None = None  # the first episode's seed; default: 10_000 + the run's steps (its final evaluation)
    final_eval_starts: int | None = None  # mazes: start cells spread over the maze; default: the run's
    output_dir: Path | None = None  # eval_metrics.json there (default: only printed)
    trace_dir: Path | None = None  # one episode step by step there: trace.json (+ episode.mp4 for a viva agent)
    device: str | None = None  # None: the GPU when there is one (cuda, else mps), else cpu (viva_lerobot.device)

    def __post_init__(self):
        self.device = resolve_device(self.device)
        if self.seed is not None:
            from viva_lerobot.rl.seeding import check_seed

            check_seed(self.seed)


NAME = "viva-eval-policy"
METRICS_FILE = "eval_metrics.json"


def evaluate_saved(cfg: EvalPolicyConfig) -> dict:
    from viva_lerobot.outputs import check_output_dir, record_outputs, write_atomic
    from viva_lerobot.rl.hub_policy import SACRLPDPolicy
    from viva_lerobot.rl.saved_agent import TRACE_FILE, TRACE_VIDEO, evaluate_policy, trace_policy

    if cfg.policy.path is None:
        raise VivaError("--policy.path is required (a viva-rl run's <output_dir>/agent_final, or a hub repo id)")
    if cfg.eval_episodes is not None and cfg.eval_episodes < 1:
        raise VivaError(f"--eval_episodes must be a positive integer, got {cfg.eval_episodes}")
    # The outputs are checked before any work (viva_lerobot/outputs.py): outside the agent's folder, and no file
    # there that this command did not write.
    inputs = {"agent": cfg.policy.path if Path(cfg.policy.path).expanduser().is_dir() else None}
    if cfg.trace_dir is not None:
        check_output_dir(cfg.trace_dir, "--trace_dir", (TRACE_FILE, TRACE_VIDEO), NAME, inputs)
    if cfg.output_dir is not None:
        check_output_dir(cfg.output_dir, "--output_dir", (METRICS_FILE,), NAME, inputs)
    policy = SACRLPDPolicy.from_pretrained(cfg.policy.path, device=cfg.device)
    result = {"policy": str(cfg.policy.path),
              **evaluate_policy(policy, cfg.eval_episodes, cfg.seed, cfg.device, cfg.final_eval_starts)}
    line = (f"{result['method']} agent {cfg.policy.path}: success {result['success']:.3f}, return "
            f"{result['return']:.3f}, length {result['length']:.1f} ({result['episodes']} episodes from seed "
            f"{result['seed']})")
    if "multistart_success" in result:
        line += f"; from {len(result['multistart'])} start cells: success {result['multistart_success']:.3f}"
    if cfg.trace_dir is not None:
        trace = trace_policy(policy, cfg.trace_dir, result["seed"], cfg.device)
        line += (f"; traced the episode of seed {trace['seed']} (return {trace['return']:g}) -> "
                 f"{Path(cfg.trace_dir) / TRACE_FILE}" + (f", {Path(cfg.trace_dir) / trace['video']}" if "video" in trace else ""))
    if cfg.output_dir is not None:
        out = Path(cfg.output_dir)
        write_atomic(out / METRICS_FILE, json.dumps(result, indent=2))
        record_outputs(out, NAME, [METRICS_FILE])
        line += f" -> {out / METRICS_FILE}"
    print(line)
    return result


def main(argv: list[str] | None = None) -> None:
    cli.run(NAME, EvalPolicyConfig, evaluate_saved, argv)


if __name__ == "__main__":
    main()
