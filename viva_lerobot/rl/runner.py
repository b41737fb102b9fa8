"""`viva-rl`: online RL on a maze with SAC-RLPD, the ViVa reward and the paper's baselines.

Methods (one code path, `--method`):
- `viva`: prior data in every batch (50/50) and the frozen value's term in the reward;
- `rlpd`: the same agent and batches, extrinsic reward only;
- `sac`:  no prior data at all;
- `jsrl`: a behaviour-cloned guide from the prior data acts for the first h steps of each
  training episode (h on a curriculum), the learner is RLPD; evaluation with h = 0.

Checkpoints (agent, replay buffer, RNG and loop state) are written atomically every
`checkpoint_every` env steps; `--resume=true` continues from the last one (the interrupted
episode is restarted: a simulator's state is not checkpointed).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.sysutil import release_free_memory
from viva_lerobot.rl.agent import SACRLPD, SACRLPDConfig
from viva_lerobot.rl.envs import FlatMazeEnv, MazeEnvConfig
from viva_lerobot.rl.jsrl import Curriculum, JSRLConfig, train_bc
from viva_lerobot.rl.replay import NEXT_VALUES, REWARDS, VALUES, ReplayBuffer, sample_symmetric
from viva_lerobot.rl.reward import REWARD_FORMS, check_reward_form, viva_reward  # noqa: F401  (re-exported)

log = logging.getLogger(__name__)
METHODS = ("viva", "rlpd", "sac", "jsrl")
TRIM_EVERY = 20  # env steps between heap trims (sysutil.release_free_memory: glibc fragments otherwise)


@dataclass
class RLConfig:
    method: str = "viva"
    env: MazeEnvConfig = field(default_factory=MazeEnvConfig)
    agent: SACRLPDConfig = field(default_factory=SACRLPDConfig)
    dataset_root: Path | None = None  # prior data (a LeRobot dataset); unused by `sac`
    value_dir: Path | None = None  # a frozen value saved by viva-train (`<output_dir>/final`)
    beta: float = 0.01  # weight of the value term
    reward_form: str = "value"  # "value": r + beta V(s, g); "potential": r + beta (gamma V(s', g) - V(s, g))
    reward_shift: float = -1.0  # added to every reward of the batch at update time (rlpd.md, antmaze)
    steps: int = 20000  # env steps
    start_training: int = 1000  # env steps of random actions before the first update
    eval_every: int = 2000
    eval_episodes: int = 10
    checkpoint_every: int = 5000
    replay_capacity: int = 1_000_000
    jsrl: JSRLConfig = field(default_factory=JSRLConfig)
    seed: int = 0
    output_dir: Path = Path("outputs/rl")
    resume: bool = False
    device: str = "cpu"
    torch_threads: int = 0  # 0: leave torch's default
    progress: bool = True


# ----------------------------------------------------------------------------- reward
def make_reward_fn(value, goal: np.ndarray | None, beta: float, form: str, gamma: float, shift: float):
    """The update-time reward, computing the frozen value on the batch (`viva_reward`)."""
    check_reward_form(form)
    g = None if goal is None else torch.as_tensor(goal, dtype=torch.float32)[None]

    def reward_fn(obs: torch.Tensor, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        if value is None:
            return viva_reward(rewards, shift)
        v = value.value(obs, g)
        v_next = value.value(next_obs, g) if form == "potential" else None
        return viva_reward(rewards, shift, beta, form, gamma, v, v_next)

    return reward_fn


def state_values(value, goal: np.ndarray, states: np.ndarray, batch_size: int = 8192) -> np.ndarray:
    """V(s, g) of many states (float32), in batches under no_grad."""
    g = torch.as_tensor(goal, dtype=torch.float32)[None]
    out = [value.value(torch.from_numpy(np.ascontiguousarray(states[i:i + batch_size])), g).float().cpu().numpy()
           for i in range(0, len(states), batch_size)]
    return np.concatenate(out).reshape(-1) if out else np.zeros(0, np.float32)


# ----------------------------------------------------------------------------- evaluation
def evaluate(agent: SACRLPD, env: FlatMazeEnv, episodes: int, seed: int) -> dict:
    successes, returns, lengths = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        ret, t, success = 0.0, 0, False
        while True:
            obs, r, term, trunc, info = env.step(agent.act(obs, deterministic=True))
            ret += r
            t += 1
            if term or trunc:
                success = bool(info.get("success", term))
                break
        successes.append(success)
        returns.append(ret)
        lengths.append(t)
    return {"success": float(np.mean(successes)), "return": float(np.mean(returns)), "length": float(np.mean(lengths))}


def steps_to(history: list[dict], threshold: float = 0.8) -> int | None:
    for h in history:
        if h["success"] >= threshold:
            return int(h["step"])
    return None


def halfway_success(history: list[dict], steps: int) -> float | None:
    """The evaluation success at half the budget (the last evaluation at or before it)."""
    before = [h for h in history if h["step"] <= steps // 2]
    return before[-1]["success"] if before else None


# ----------------------------------------------------------------------------- checkpoints
def _save_checkpoint(out: Path, agent: SACRLPD, replay: ReplayBuffer, state: dict) -> None:
    tmp = out / f".checkpoint.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save({"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}, tmp / "agent.pt")
    np.savez(tmp / "replay.npz", size=replay.size, next=replay._next,
             **{k: getattr(replay, k)[:replay.size] for k in replay.arrays})
    (tmp / "state.json").write_text(json.dumps(state))
    final = out / "checkpoint"
    old = out / f".checkpoint.old-{os.getpid()}"
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def _load_checkpoint(out: Path, replay: ReplayBuffer, device: str):
    ck = out / "checkpoint"
    blob = torch.load(ck / "agent.pt", weights_only=True, map_location=device)
    agent = SACRLPD.from_state_dict(blob["agent"], device=device)
    torch.set_rng_state(blob["torch_rng"])
    with np.load(ck / "replay.npz") as z:
        replay.size, replay._next = int(z["size"]), int(z["next"])
        for k in replay.arrays:
            getattr(replay, k)[:replay.size] = z[k]
    return agent, json.loads((ck / "state.json").read_text())


# ----------------------------------------------------------------------------- the loop
def run(cfg: RLConfig) -> dict:
    from tqdm.auto import tqdm

    if cfg.method not in METHODS:
        raise VivaError(f"--method must be one of {', '.join(METHODS)}, got {cfg.method!r}")
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "metrics.json").exists() and not cfg.resume:
        raise VivaError(f"{out}: a finished run is already there (choose another --output_dir)")
    import draccus

    (out / "config.yaml").write_text(draccus.dump(cfg))
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    env = FlatMazeEnv(cfg.env)
    eval_env = FlatMazeEnv(cfg.env)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    goal_xy = cfg.env.goal_xy()
    uses_prior = cfg.method in ("viva", "rlpd", "jsrl")

    offline = None
    prior_states = None
    if uses_prior:
        if cfg.dataset_root is None:
            raise VivaError(f"--method={cfg.method} needs prior data: --dataset_root=<LeRobot dataset>")
        from viva_lerobot.rl.prior import load_prior

        offline, index = load_prior(cfg.dataset_root, goal_xy, cfg.agent.action_clip, cfg.seed)
        prior_states = offline.observations
        if prior_states.shape[1] != obs_dim:
            raise VivaError(f"{cfg.dataset_root}: prior states have {prior_states.shape[1]} dims but the "
                            f"{cfg.env.robot} maze env has {obs_dim}")
    value, goal = None, None
    if cfg.method == "viva":
        if cfg.value_dir is None:
            raise VivaError("--method=viva needs a frozen value: --value_dir=<viva-train output>/final")
        from viva_lerobot.icvf.model import ICVFValue
        from viva_lerobot.rl.prior import goal_state

        if not (Path(cfg.value_dir) / "config.json").exists():
            raise VivaError(f"{cfg.value_dir}: not a saved value (no config.json)")
        value = ICVFValue.from_pretrained(cfg.value_dir).to(cfg.device).eval()
        for p in value.parameters():
            p.requires_grad_(False)
        goal = goal_state(prior_states, goal_xy)
        if tuple(value.config.obs_shape) != (obs_dim,):
            raise VivaError(f"{cfg.value_dir}: the value takes observations of shape {tuple(value.config.obs_shape)}, "
                            f"the env gives ({obs_dim},)")
    check_reward_form(cfg.reward_form)
    if value is not None:  # the frozen value of every prior transition, once (see replay.VALUES)
        offline.set_values(state_values(value, goal, offline.observations),
                           state_values(value, goal, offline.next_observations))

    replay = ReplayBuffer(obs_dim, act_dim, min(cfg.replay_capacity, cfg.steps), seed=cfg.seed,
                          with_values=value is not None)
    value_of = (lambda o: float(state_values(value, goal, np.asarray(o, np.float32)[None])[0])) if value is not None else None
    guide, curriculum = None, None
    if cfg.method == "jsrl":
        guide = train_bc(offline.observations, offline.actions, cfg.jsrl, cfg.seed)
        curriculum = Curriculum(cfg.jsrl, cfg.env.episode_length, rng)

    step, history, episodes, train_successes = 0, [], 0, 0  # training episodes that reached the goal
    if cfg.resume and (out / "checkpoint").exists():
        agent, st = _load_checkpoint(out, replay, cfg.device)
        step, history, episodes = st["step"], st["history"], st["episodes"]
        train_successes = st.get("train_successes", 0)
        rng.bit_generator.state = st["rng"]
        replay.rng.bit_generator.state = st["replay_rng"]
        if offline is not None:
            offline.rng.bit_generator.state = st["offline_rng"]
        if curriculum is not None:
            curriculum.load(st["curriculum"])
        log.info("resumed %s at env step %d", out, step)
    else:
        agent = SACRLPD(obs_dim, act_dim, cfg.agent, device=cfg.device)
    log.info("viva-rl agent %s", agent.precision.describe())
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps({"event": "start", "step": step, "method": cfg.method}) + "\n")

    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    obs_v = value_of(obs) if value_of else None
    ep_t, ep_ret, h = 0, 0.0, (curriculum.episode_h() if curriculum else 0)
    start_time, start_step = time.time(), step
    bar = tqdm(total=cfg.steps, initial=step, desc=f"{cfg.method} seed {cfg.seed}", unit="step", disable=not cfg.progress)
    metrics = {}
    while step < cfg.steps:
        if guide is not None and ep_t < h:  # JSRL: the guide acts for the first h steps
            action = guide.act(obs)
        elif step < cfg.start_training:
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
        else:
            action = agent.act(obs)
        next_obs, r, term, trunc, info = env.step(action)
        next_v = value_of(next_obs) if value_of else None
        replay.insert(obs, action, r, next_obs, term, obs_v, next_v)  # mask zero on true terminals only
        obs, obs_v, ep_t, ep_ret = next_obs, next_v, ep_t + 1, ep_ret + r
        step += 1
        if term or trunc:
            episodes += 1
            train_successes += int(term)
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            obs_v = value_of(obs) if value_of else None
            ep_t, ep_ret = 0, 0.0
            h = curriculum.episode_h() if curriculum else 0
        if step >= cfg.start_training:
            n = cfg.agent.batch_size
            if offline is not None:
                batch = sample_symmetric(replay, offline, n, cfg.agent.utd_ratio)
            else:
                batch = replay.sample(n * cfg.agent.utd_ratio)
            batch[REWARDS] = viva_reward(batch[REWARDS], cfg.reward_shift, cfg.beta, cfg.reward_form, cfg.agent.gamma,
                                         batch.get(VALUES), batch.get(NEXT_VALUES))
            metrics = agent.update(batch, return_metrics=step % 1000 == 0) or metrics
            if step % TRIM_EVERY == 0:
                release_free_memory()
        if step % cfg.eval_every == 0 or step == cfg.steps:
            ev = evaluate(agent, eval_env, cfg.eval_episodes, seed=10_000 + step)
            ev.update(step=step, episodes=episodes, train_successes=train_successes,
                      wall_s=round(time.time() - start_time, 1),
                      steps_per_s=round((step - start_step) / max(time.time() - start_time, 1e-9), 2), **metrics)
            if curriculum is not None:
                curriculum.on_eval(ev["success"])
                ev["jsrl_h"] = curriculum.h
            history.append(ev)
            with (out / "log.jsonl").open("a") as f:
                f.write(json.dumps(ev) + "\n")
            bar.set_postfix(success=ev["success"], ret=round(ev["return"], 2))
        if step % cfg.checkpoint_every == 0 and step < cfg.steps:
            st = {"step": step, "history": history, "episodes": episodes, "train_successes": train_successes,
                  "rng": rng.bit_generator.state,
                  "replay_rng": replay.rng.bit_generator.state,
                  "offline_rng": offline.rng.bit_generator.state if offline is not None else None,
                  "curriculum": curriculum.state() if curriculum else None}
            _save_checkpoint(out, agent, replay, st)
        bar.update(1)
    bar.close()
    result = {
        "method": cfg.method, "seed": cfg.seed, "steps": cfg.steps,
        "final_success": history[-1]["success"], "final_return": history[-1]["return"],
        "halfway_success": halfway_success(history, cfg.steps),
        "steps_to_0.8": steps_to(history, 0.8),
        "history": history, "wall_s": round(time.time() - start_time, 1),
        "precision": agent.precision.label,
    }
    tmp = out / "metrics.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out / "metrics.json")
    torch.save(agent.state_dict(), out / "agent_final.pt")
    shutil.rmtree(out / "checkpoint", ignore_errors=True)
    env.close()
    eval_env.close()
    print(f"{cfg.method} seed {cfg.seed}: final success {result['final_success']:.2f} "
          f"(halfway {result['halfway_success']}), steps to 0.8: {result['steps_to_0.8']} -> {out / 'metrics.json'}")
    return result
