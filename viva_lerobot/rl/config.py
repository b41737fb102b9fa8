"""The settings of a `viva-rl` run: `RLConfig` (the command line) and `DreamerConfig` (its `--dreamer.*`).

The floor below every module that reads a run's settings (runner.py, the loop; run_setup.py; evaluation.py;
metrics.py; hub_policy.py, saved_agent.py, online_recorder.py; dreamer.py, the DreamerV2 adapter), so none of them imports another to get them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import viva_lerobot.rl.reward as R
from viva_lerobot.device import resolve_device
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rl.agent import SACRLPDConfig
from viva_lerobot.rl.envs import EnvConfig, MazeEnvConfig
from viva_lerobot.rl.jsrl import JSRLConfig
from viva_lerobot.rl.prior import GoalConfig
from viva_lerobot.rl.seeding import check_seed, run_seeds

METHODS = ("viva", "rlpd", "sac", "jsrl", "vptr", "dreamerv2")
PRIOR_METHODS = ("viva", "rlpd", "jsrl", "vptr")


@dataclass
class DreamerConfig:
    """What `--method=dreamerv2` passes to sheeprl beside the run's own settings."""

    size: str = "paper"  # paper | small | tiny (dreamer.SIZES)
    # Any other sheeprl (hydra) settings of its dreamer_v2 experiment, after the size's, e.g.
    # ["algo.replay_ratio=0.5", "algo.per_rank_batch_size=32"].
    overrides: list[str] = field(default_factory=list)
    precision: str = "auto"  # auto (bf16 only where the hardware has it) | no (float32) | bf16
    keep_buffer: bool = False  # keep sheeprl's memory-mapped replay buffer in the run folder at the end


@dataclass
class RLConfig:
    # --help shows these groups only for these methods (viva_lerobot.scripts.cli.help_text).
    HELP_ONLY_WITH: ClassVar[dict[str, tuple[str, tuple[str, ...]]]] = {
        "jsrl": ("method", ("jsrl",)), "dreamer": ("method", ("dreamerv2",))}

    method: str = "viva"
    env: EnvConfig = field(default_factory=MazeEnvConfig)
    agent: SACRLPDConfig = field(default_factory=SACRLPDConfig)
    dataset: DatasetRef = field(default_factory=DatasetRef)  # the prior data (a LeRobot dataset); unused by `sac`
    value: ValueRef = field(default_factory=ValueRef)  # the frozen value (viva-train's `<output_dir>/final`); viva, vptr
    goal: GoalConfig = field(default_factory=GoalConfig)  # the goal observation of V(s, g)
    # The reward's settings; their defaults are the formula's, shared with the reward model (rl/reward.py).
    beta: float = R.DEFAULT_BETA  # weight of the value term
    # "value": r + beta V(x, g), x = s or s' (--value_of); "potential": r + beta (gamma V(s', g) - V(s, g))
    reward_form: str = R.DEFAULT_REWARD_FORM
    value_of: str = R.DEFAULT_VALUE_OF  # state | next_state: which V the value form adds (the method's code: next_state)
    reward_scale: float = R.DEFAULT_REWARD_SCALE  # the shaped reward is reward_scale * (r + bonus) + reward_shift
    reward_shift: float = R.DEFAULT_REWARD_SHIFT  # added to every reward of the batch at update time (RLPD's antmaze setting)
    # The potential form: a terminal state's potential is 0 (gamma * mask * V(s')), as potential-based shaping
    # needs (rl/reward.py); false gives the form as it was before (V(s') kept at terminals).
    terminal_potential: bool = R.DEFAULT_TERMINAL_POTENTIAL
    # The potential form's discount: beta * (potential_gamma * V(s', g) - V(s, g)). None: the agent's gamma, Ng et
    # al.'s policy-invariant form; since V <= 0 it pays beta * (1 - gamma) * |V(s)| a step for standing still, most
    # far from the goal. 1.0: beta * (V(s') - V(s)), the potential variant of the ViVa authors' own code, no
    # such pay (it equals the invariant form plus the value form's beta * (1 - gamma) * V(s')).
    potential_gamma: float | None = None
    steps: int = 20000  # env steps
    start_training: int = 1000  # env steps of random actions before the first update
    # The evaluation schedule. The tables read two points, halfway (the last curve point at or before
    # steps // 2: `halfway_step`) and final, always
    # evaluated with `eval_episodes`; the curves also get a point every `eval_freq` steps from `eval_from` on,
    # with `curve_episodes` episodes (0: eval_episodes). Evaluation episodes are seeded 10_000 + step, so a
    # point's first k episodes are the same whatever k is, and nothing here changes the training transitions.
    eval_freq: int = 2000
    eval_episodes: int = 10
    curve_episodes: int = 0
    eval_from: int = 0  # no curve point before this env step (e.g. start_training: the untrained policy)
    # Mazes: the final agent is also evaluated from this many start cells spread over the maze (at least
    # 6 moves from the goal), 2 episodes each, beside the paper's single start (0: off).
    final_eval_starts: int = 0
    save_freq: int = 5000  # env steps between checkpoints (lerobot-train's name)
    replay_capacity: int = 1_000_000
    jsrl: JSRLConfig = field(default_factory=JSRLConfig)
    dreamer: DreamerConfig = field(default_factory=DreamerConfig)  # --method=dreamerv2 only
    seed: int = 0  # seeds everything random in the run (rl/seeding.py); metrics.json records each part's seed
    output_dir: Path = Path("outputs/rl")
    resume: bool = False
    device: str | None = None  # None: the GPU when there is one (cuda, else mps), else cpu (viva_lerobot.device)
    torch_threads: int = 0  # 0: leave torch's default
    progress: bool = True
    keep_replay: bool = False  # also write the final replay buffer (replay.npz) beside agent_final/
    # Also write every finished training episode as a LeRobot dataset, <output_dir>/online_dataset (rl/online_recorder.py).
    record_dataset: bool = False

    def __post_init__(self):
        self.device = resolve_device(self.device)
        check_seed(self.seed)
        R.check_reward_numbers(beta=self.beta, reward_scale=self.reward_scale, reward_shift=self.reward_shift,
                               potential_gamma=self.potential_gamma)

    def seeds(self) -> dict[str, int]:
        """The seed of every random stream of the run, from --seed (and --agent.seed where given): rl/seeding.py."""
        return run_seeds(self.seed, self.agent.seed)

    def shaping_gamma(self) -> float:
        """The gamma of the potential form's term (`potential_gamma`, else the agent's)."""
        return self.agent.gamma if self.potential_gamma is None else self.potential_gamma
