"""`viva-rl --method=dreamerv2`: the paper's DreamerV2 baseline, run by sheeprl (not written here).

A thin adapter between the toolkit's tasks and sheeprl's DreamerV2 (`pip install 'viva-lerobot[dreamer]'`
then `pip install --no-deps sheeprl==0.8.4`, see pyproject.toml for why the two steps):

- the env: the run's own `EnvConfig.make()` (the same task, horizon, sparse reward and `info["success"]`
  as every other method), its observations cut down to what the agent reads (`image`, or the state keys
  of `--env.policy_obs=state`), handed to sheeprl through its `env.wrapper` hook (`make_sheeprl_env`).
  sheeprl's own `make_env` then does what it does for every task: the actions exposed in [-1, 1]
  (`NormalizeAction`), the images resized to DreamerV2's fixed 64 x 64 and made channel-first, a
  `TimeLimit` at the task's horizon;
- the algorithm: sheeprl's `exp=dreamer_v2` configuration, composed with hydra's compose API and run by
  sheeprl's own `run_algorithm` (what its `sheeprl` command does after parsing), with the run's budget
  (`--steps`, `--start_training` as `algo.learning_starts`), seed, device and threads, one env, no prior
  data (as in the paper), and `--dreamer.overrides` for anything else (model sizes, batch, replay ratio);
- the evaluation: sheeprl has no periodic evaluation, so the adapter's checkpoint callback (sheeprl's
  `CheckpointCallback`, which also saves the checkpoint, every `--eval_freq` env steps and at the end)
  plays `--eval_episodes` deterministic (greedy) episodes of the checkpointed agent on a fresh env, with
  viva-rl's evaluation seeds (10_000 + step + episode), and appends the figures to `log.jsonl`;
  `metrics.json` has viva-rl's keys (`final_*`, `halfway_*`, `steps_to_0.8`, `history`, `metric`), so
  `viva-sweep --methods='[..., dreamerv2]'` tables it beside the others.

A run that was interrupted starts over (`--resume=true` reuses finished runs only): sheeprl's replay buffer
is not checkpointed here (it is the size of every image of the run).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)

SHEEPRL_VERSION = "0.8.4"
INSTALL = f"pip install 'viva-lerobot[dreamer]' && pip install --no-deps sheeprl=={SHEEPRL_VERSION}"
# The sheeprl settings the adapter owns (the task, the budget, the outputs): not settable by --dreamer.overrides.
OWNED = ("exp", "env", "env.", "algo.total_steps", "algo.learning_starts", "algo.cnn_keys.", "algo.mlp_keys.",
         "algo.run_test", "seed", "checkpoint.", "fabric.", "log_root", "root_dir", "run_name", "buffer.size",
         "buffer.checkpoint", "num_threads", "model_manager.")


def _sizes(units: int, cnn: int, stoch: int, batch: int, seq: int, pretrain: int) -> list[str]:
    return [f"algo.dense_units={units}", f"algo.world_model.recurrent_model.recurrent_state_size={units}",
            f"algo.world_model.transition_model.hidden_size={units}",
            f"algo.world_model.representation_model.hidden_size={units}",
            f"algo.world_model.encoder.cnn_channels_multiplier={cnn}",
            f"algo.world_model.stochastic_size={stoch}", f"algo.world_model.discrete_size={stoch}",
            f"algo.per_rank_batch_size={batch}", f"algo.per_rank_sequence_length={seq}",
            f"algo.per_rank_pretrain_steps={pretrain}"]


# Model and batch sizes (`--dreamer.size`), as sheeprl overrides. `paper`: sheeprl's dreamer_v2 defaults, the
# DreamerV2 paper's (dense 400 x 4 layers, RSSM 600, 32 x 32 latents, CNN x48, batch 16 x 50, 100 pretraining
# steps, replay ratio 0.2, imagination horizon 15). `small` and `tiny`: for this CPU (their speeds:
# docs/results.md, "DreamerV2 on a CPU"), the same algorithm with a smaller world model and batch; `tiny` is
# the tests'.
SIZES = {
    "paper": [],
    "small": _sizes(units=128, cnn=16, stoch=16, batch=16, seq=32, pretrain=20) + ["algo.mlp_layers=2"],
    "tiny": _sizes(units=32, cnn=4, stoch=8, batch=4, seq=8, pretrain=2) + ["algo.mlp_layers=1", "algo.horizon=5"],
}


# What sheeprl imports (module: its distribution), the `dreamer` extra of pyproject.toml: sheeprl itself is
# installed without its requirements (--no-deps), so nothing else checks that they are there.
SHEEPRL_NEEDS = {"lightning": "lightning", "hydra": "hydra-core", "omegaconf": "omegaconf",
                 "torchmetrics": "torchmetrics", "dotenv": "python-dotenv", "rich": "rich"}


def require_sheeprl():
    import importlib.util

    missing = [dist for module, dist in SHEEPRL_NEEDS.items() if importlib.util.find_spec(module) is None]
    if missing:
        raise VivaError(f"--method=dreamerv2 runs sheeprl's DreamerV2, whose requirements {', '.join(missing)} "
                        f"are not installed: {INSTALL}")
    try:
        import sheeprl
    except ImportError as e:
        raise VivaError(f"--method=dreamerv2 runs sheeprl's DreamerV2, which is not installed ({e}): {INSTALL}") from e
    if sheeprl.__version__ != SHEEPRL_VERSION:
        log.warning("sheeprl %s is installed; the adapter is written and tested against %s",
                    sheeprl.__version__, SHEEPRL_VERSION)
    return sheeprl


# ----------------------------------------------------------------------------- the env, for sheeprl
def agent_keys(env_cfg) -> tuple[list[str], list[str]]:
    """(cnn keys, mlp keys) of sheeprl's encoder: the image, or the state keys the agent reads."""
    return (["image"], []) if env_cfg.policy_obs == "image" else ([], list(env_cfg.policy_keys()))


class AgentObs(gym.ObservationWrapper):
    """The env's dict observations cut down to the keys the agent reads (float32 for states)."""

    def __init__(self, env: gym.Env, keys: list[str]):
        super().__init__(env)
        space = env.observation_space
        missing = [k for k in keys if k not in space.spaces]
        if missing:
            raise VivaError(f"the env gives {sorted(space.spaces)} observations; the agent reads {missing}")
        self.keys = keys
        self.observation_space = gym.spaces.Dict({
            k: space[k] if space[k].dtype == np.uint8 else gym.spaces.Box(-np.inf, np.inf, space[k].shape, np.float32)
            for k in keys})

    def observation(self, observation):
        return {k: observation[k] if self.observation_space[k].dtype == np.uint8
                else np.asarray(observation[k], np.float32) for k in self.keys}


def load_run_config(config_path: str):
    import draccus

    from viva_lerobot.rl.config import RLConfig

    return draccus.parse(RLConfig, config_path=config_path, args=[])


def make_sheeprl_env(config_path: str) -> gym.Env:
    """The run's task (`config.yaml` of the run folder), as sheeprl's `env.wrapper` target builds it."""
    cfg = load_run_config(config_path)
    env = cfg.env.make()
    if cfg.env.policy_obs != "image" and hasattr(env.unwrapped, "render_images"):
        env.unwrapped.render_images = False  # nobody reads the images (as viva-rl's Setup)
    cnn, mlp = agent_keys(cfg.env)
    return AgentObs(env, cnn + mlp)


# ----------------------------------------------------------------------------- the run
def sheeprl_overrides(cfg, config_path: Path, sheeprl_dir: Path, precision: str) -> list[str]:
    """The hydra overrides of sheeprl's dreamer_v2 experiment for this run."""
    if cfg.dreamer.size not in SIZES:
        raise VivaError(f"--dreamer.size must be one of {', '.join(SIZES)}, got {cfg.dreamer.size!r}")
    for o in cfg.dreamer.overrides:
        key = o.lstrip("+~").split("=", 1)[0]
        if any(key == k or (k.endswith(".") and key.startswith(k)) for k in OWNED):
            raise VivaError(f"--dreamer.overrides: {o!r} sets what the run's own settings decide "
                            f"(the task, budget, seed, device, outputs: use viva-rl's flags)")
    cnn, mlp = agent_keys(cfg.env)
    accelerator = "cuda" if str(cfg.device).startswith("cuda") else "cpu"
    callback = (f"[{{_target_:viva_lerobot.rl.dreamer_eval.EvaluationCallback,output_dir:'{cfg.output_dir}',"
                f"episodes:{cfg.eval_episodes},keep_last:1}}]")
    return [
        "exp=dreamer_v2",
        "env=default",  # the exp's Atari env replaced by the toolkit's task
        f"env.id=viva_{cfg.env.type}",
        f"env.wrapper={{_target_:viva_lerobot.rl.dreamer.make_sheeprl_env,config_path:'{config_path}'}}",
        "env.num_envs=1",
        "env.sync_env=True",
        "env.capture_video=False",
        "env.action_repeat=1",
        f"env.max_episode_steps={cfg.env.episode_length}",
        f"algo.cnn_keys.encoder=[{','.join(cnn)}]",
        f"algo.mlp_keys.encoder=[{','.join(mlp)}]",
        f"algo.cnn_keys.decoder=[{','.join(cnn)}]",  # the world model reconstructs what it reads
        f"algo.mlp_keys.decoder=[{','.join(mlp)}]",
        f"algo.total_steps={cfg.steps}",
        f"algo.learning_starts={cfg.start_training}",
        "algo.run_test=False",  # the callback evaluates, with viva-rl's protocol
        f"buffer.size={min(cfg.replay_capacity, cfg.steps)}",
        "buffer.checkpoint=False",
        f"checkpoint.every={cfg.eval_freq}",
        "checkpoint.save_last=True",
        f"fabric.accelerator={accelerator}",
        f"fabric.precision={precision}",
        f"fabric.callbacks={callback}",
        "model_manager.disabled=True",
        f"metric.log_every={cfg.eval_freq}",
        f"seed={cfg.seed}",
        f"num_threads={cfg.torch_threads or 1}",
        f"log_root='{sheeprl_dir.parent}'",  # sheeprl logs in <output_dir>/sheeprl/run/version_0
        f"root_dir={sheeprl_dir.name}",
        "run_name=run",
        *SIZES[cfg.dreamer.size],
        *cfg.dreamer.overrides,
    ]


def compose_sheeprl(overrides: list[str]):
    """sheeprl's configuration (its `config` with these hydra overrides), resolved as its `sheeprl` command does."""
    from hydra import compose, initialize_config_module
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException
    from sheeprl.utils.utils import dotdict

    try:
        with initialize_config_module(config_module="sheeprl.configs", version_base="1.3"):
            composed = compose(config_name="config", overrides=overrides)
        return dotdict(OmegaConf.to_container(composed, resolve=True, throw_on_missing=True))
    except (HydraException, OmegaConfBaseException) as e:
        raise VivaError(f"sheeprl's configuration refuses the overrides (--dreamer.overrides?): "
                        f"{' '.join(str(e).split())[:400]}") from e


def run_dreamer(cfg) -> dict:
    """viva-rl's `run` for `--method=dreamerv2`: sheeprl trains, the callback evaluates, metrics.json at the end."""
    import draccus
    import torch

    from viva_lerobot.precision import resolve as resolve_precision
    from viva_lerobot.rl.metrics import write_run_metrics

    cfg.env.check()
    if cfg.eval_freq < 1 or cfg.steps < 1 or cfg.eval_episodes < 1:
        raise VivaError("--steps, --eval_freq and --eval_episodes must be positive")
    out = Path(cfg.output_dir).resolve()
    if (out / "metrics.json").exists():
        if not cfg.resume:
            raise VivaError(f"{out}: a finished run is already there (choose another --output_dir)")
        log.info("%s already finished; nothing to do", out)
        return json.loads((out / "metrics.json").read_text())
    require_sheeprl()
    from sheeprl.cli import check_configs, run_algorithm

    sheeprl_dir, config_path = out / "sheeprl", out / "config.yaml"
    prec = resolve_precision(cfg.dreamer.precision, cfg.device, "dreamer.precision")
    if prec.name == "fp16":
        raise VivaError("dreamer.precision=fp16 is not supported: use auto, no or bf16")
    log.info("dreamerv2 (sheeprl) %s", prec.describe())
    overrides = sheeprl_overrides(cfg, config_path, sheeprl_dir, "bf16-mixed" if prec.is_bf16 else "32-true")
    scfg = compose_sheeprl(overrides)  # a bad setting stops here, before anything is written
    if (out / "log.jsonl").exists() or sheeprl_dir.exists():
        log.warning("%s: an unfinished dreamerv2 run; starting it over (sheeprl's buffer is not checkpointed)", out)
        shutil.rmtree(sheeprl_dir, ignore_errors=True)
        (out / "log.jsonl").unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    config_path.write_text(draccus.dump(cfg))  # what make_sheeprl_env reads
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps({"event": "start", "step": 0, "method": cfg.method, "goal": None,
                            "sheeprl_overrides": overrides}) + "\n")
    start = time.time()
    check_configs(scfg)
    run_algorithm(scfg)
    history = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    history = [h for h in history if "success" in h]
    if not history or history[-1]["step"] != cfg.steps:
        raise VivaError(f"{out}: sheeprl ended without the evaluation at step {cfg.steps} "
                        f"(last: {history[-1]['step'] if history else None}); see its output above")
    if not cfg.dreamer.keep_buffer:
        for d in sheeprl_dir.glob("**/memmap_buffer"):
            shutil.rmtree(d, ignore_errors=True)
    metric = cfg.env.metric
    import sheeprl

    result = write_run_metrics(out, cfg, history, time.time() - start, prec.label, None, sheeprl=sheeprl.__version__,
                               seeds={"run": cfg.seed, "sheeprl": cfg.seed},  # sheeprl seeds all of its parts itself
                               checkpoint=str(next(iter(sorted(sheeprl_dir.glob("**/checkpoint/*.ckpt"))), "")))
    print(f"{cfg.method} seed {cfg.seed}: final {metric} {result[f'final_{metric}']:.2f} "
          f"(halfway {result[f'halfway_{metric}']}), steps to success 0.8: {result['steps_to_0.8']} -> "
          f"{out / 'metrics.json'}")
    return result
