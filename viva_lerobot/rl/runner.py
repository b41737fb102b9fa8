"""`viva-rl`: online RL with SAC-RLPD on any task (`--env.type`), the ViVa reward and the paper's baselines.

Methods (one code path, `--method`):
- `viva`: prior data in every batch (50/50) and the frozen value's term in the reward;
- `rlpd`: the same agent and batches, extrinsic reward only;
- `sac`:  no prior data at all;
- `jsrl`: a behaviour-cloned guide from the prior data acts for the first h steps of each training
  episode, then the learner (Uchendu et al. 2023, `rl/jsrl.py`); the curriculum moves h one stage
  shorter when the combined policy's evaluation holds up; the reported evaluation is the learner alone;
- `vptr`: V-PTR, the agent reads the frozen value's image encoder e(o) instead of learning its own
  (features computed once per frame; with a state policy, the same state keys as the other methods
  beside e(o)), with prior data and the extrinsic reward only;
- `dreamerv2`: the DreamerV2 baseline, sheeprl's implementation on the same task, budget and seed, no prior
  data (`rl/dreamer.py`; the optional extra `viva-lerobot[dreamer]`); the agent, prior and value settings
  are not used, `--dreamer.*` are.

The agent reads the task's `policy_obs` (a state, or an image: then it is DrQ-RLPD), the value reads
what it was trained on (`observation.state` or `observation.image`); the goal of V(s, g) comes from
`--goal.*` (`rl/prior.py`). The frozen value of every transition is computed once and stored with it
(at load time for the prior data, per frame; at the env step online).

Checkpoints (agent, replay buffer, RNG and loop state) are written atomically every
`save_freq` env steps; `--resume=true` continues from the last one (the interrupted
episode is restarted: a simulator's state is not checkpointed).

The final agent is `<output_dir>/agent_final/` in the hub's folder format; `--record_dataset=true` also
writes the finished training episodes as a LeRobot dataset, `<output_dir>/online_dataset` (rl/online_recorder.py).

This module is the loop (`run`); its parts have a module each: the settings (rl/config.py), setting up a
run (rl/run_setup.py), the frozen value (rl/frozen_value.py), evaluation (rl/evaluation.py), checkpoints
(rl/checkpoint.py) and metrics.json (rl/metrics.py).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.files import check_output_path, read_json_object, read_jsonl
from viva_lerobot.outputs import check_not_inside_inputs
from viva_lerobot.rl.agent import SACRLPD
from viva_lerobot.rl.checkpoint import load_checkpoint as _load_checkpoint
from viva_lerobot.rl.checkpoint import save_checkpoint as _save_checkpoint
from viva_lerobot.rl.config import METHODS, RLConfig
from viva_lerobot.rl.envs import MazeEnvConfig
from viva_lerobot.rl.evaluation import (
    check_schedule,
    eval_diagnostics,
    eval_episodes_at,
    evaluate,
    multistart_eval,
)
from viva_lerobot.rl.frozen_value import (
    batch_rewards,
)
from viva_lerobot.rl.hub_policy import save_agent
from viva_lerobot.rl.jsrl import Curriculum, guide_horizon, train_bc
from viva_lerobot.rl.metrics import write_run_metrics
from viva_lerobot.rl.online_recorder import OnlineRecorder, env_fps
from viva_lerobot.rl.replay import REWARDS, VALUES, ReplayBuffer, sample_symmetric
from viva_lerobot.rl.reward import viva_reward
from viva_lerobot.rl.run_setup import Setup
from viva_lerobot.sysutil import release_free_memory

log = logging.getLogger(__name__)
TRIM_EVERY = 20  # env steps between heap trims (sysutil.release_free_memory: glibc fragments otherwise)


# ----------------------------------------------------------------------------- the loop
def run(cfg: RLConfig) -> dict:
    from tqdm.auto import tqdm

    if cfg.method not in METHODS:
        raise VivaError(f"--method must be one of {', '.join(METHODS)}, got {cfg.method!r}")
    if cfg.method == "dreamerv2":
        from viva_lerobot.rl.dreamer import run_dreamer

        return run_dreamer(cfg)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    check_schedule(cfg)
    out = Path(cfg.output_dir)
    check_output_path(out, "--output_dir")
    check_not_inside_inputs(out, "--output_dir", {"prior dataset": cfg.dataset.root, "value": cfg.value.path,
                                                  "goal dataset": cfg.goal.dataset.root, "goal file": cfg.goal.file})
    if (out / "metrics.json").exists() and not cfg.resume:
        raise VivaError(f"{out}: a finished run is already there (choose another --output_dir)")
    # The log a resumed run appends to, read before anything is written (a damaged one is one line).
    old_log = read_jsonl(out / "log.jsonl", "move it away to resume the run") if cfg.resume else []
    finished = (read_json_object(out / "metrics.json", "delete it and resume again to finish the run anew")
                if cfg.resume and (out / "metrics.json").exists() else None)
    seeds = cfg.seeds()  # every random part's own stream (rl/seeding.py)
    torch.manual_seed(seeds["torch"])
    rng = np.random.default_rng(seeds["env"])  # env resets, warm-up actions, JSRL's curriculum
    su = Setup(cfg)
    if finished is not None:  # --resume of a finished run: its folder, config.yaml included, stays as it is
        log.info("%s already finished; nothing to do", out)
        return finished
    env, eval_env, offline = su.env, su.eval_env, su.offline
    shape = su.policy_shape()
    agent_dim = shape if len(shape) == 3 else shape[0]
    replay = ReplayBuffer(agent_dim, su.act_dim, min(cfg.replay_capacity, cfg.steps), seed=seeds["replay"],
                          with_values=cfg.method == "viva")
    guide, curriculum = None, None
    if cfg.method == "jsrl":
        obs_rows = offline.observations if not offline.is_image else None
        guide = train_bc(obs_rows, offline.actions, cfg.jsrl, seeds["guide"],
                         frames=(offline.frames, offline.obs_index) if offline.is_image else None)
        guide_fn = lambda o: guide.act(su.policy_obs(o))  # noqa: E731
        horizon = cfg.jsrl.horizon or guide_horizon(eval_env, guide_fn, cfg.env.episode_length, cfg.jsrl.horizon_episodes,
                                                    seed=20_000)
        curriculum = Curriculum(cfg.jsrl, horizon, rng)
        log.info("jsrl: guide horizon H = %d steps (%s)", horizon,
                 "--jsrl.horizon" if cfg.jsrl.horizon else f"median of {cfg.jsrl.horizon_episodes} guide rollouts")

    step, history, episodes, train_successes = 0, [], 0, 0  # training episodes that reached the goal
    # wall-clock of the run before this process: the checkpoint's (the time between that checkpoint and a kill
    # is lost with its work); None where a checkpoint of older code has none, and the run's wall_s then
    # counts from the resume only (metrics.json says so: wall_s_complete)
    wall_before: float | None = 0.0
    if cfg.resume and (out / "checkpoint").exists():
        agent, st = _load_checkpoint(out, replay, cfg.device)
        step, history, episodes = st["step"], st["history"], st["episodes"]
        train_successes = st.get("train_successes", 0)
        wall_before = st.get("wall_s")
        rng.bit_generator.state = st["rng"]
        replay.rng.bit_generator.state = st["replay_rng"]
        if offline is not None:
            offline.rng.bit_generator.state = st["offline_rng"]
        if curriculum is not None:
            curriculum.load(st["curriculum"])
        log.info("resumed %s at env step %d", out, step)
    else:
        agent = SACRLPD(agent_dim, su.act_dim, replace(cfg.agent, seed=seeds["agent"]), device=cfg.device)
    # written once the checkpoint has loaded, so that a resume refused for a damaged one changes nothing
    import draccus

    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(draccus.dump(cfg))
    recorder = OnlineRecorder(out, cfg, keep=episodes) if cfg.record_dataset else None
    log.info("viva-rl agent %s; %s observations %s%s", agent.precision.describe(), cfg.env.policy_obs, shape,
             " (DrQ-RLPD)" if agent.is_pixel else "")
    if old_log:  # written again from its records: a last line cut short by a kill is dropped, not appended to
        (out / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in old_log))
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps({"event": "start", "step": step, "method": cfg.method, "goal": su.goal_source,
                            "inputs": su.inputs}) + "\n")

    def learner(o):
        return agent.act(su.policy_obs(o), deterministic=True)

    raw, _ = env.reset(seed=int(rng.integers(2**31)))
    obs, obs_v = su.policy_obs(raw), su.value_of(raw)
    ep_t, h = 0, (curriculum.episode_h() if curriculum else 0)
    start_time, start_step = time.time(), step
    bar = tqdm(total=cfg.steps, initial=step, desc=f"{cfg.method} seed {cfg.seed}", unit="step", disable=not cfg.progress)
    metrics = {}
    while step < cfg.steps:
        if guide is not None and ep_t < h:  # JSRL: the guide acts for the first h steps
            action = guide.act(obs)
        elif step < cfg.start_training:
            action = rng.uniform(-1, 1, su.act_dim).astype(np.float32)
        else:
            action = agent.act(obs)
        raw_next, r, term, trunc, info = env.step(action)
        next_obs, next_v = su.policy_obs(raw_next), su.value_of(raw_next)
        replay.insert(obs, action, r, next_obs, term, obs_v, next_v)  # mask zero on true terminals only
        if recorder is not None:
            recorder.step(raw, action, r, term, trunc, info, obs_v, next_v)
        raw, obs, obs_v, ep_t = raw_next, next_obs, next_v, ep_t + 1
        step += 1
        if term or trunc:
            episodes += 1
            train_successes += int(bool(info.get("success", term)))
            raw, _ = env.reset(seed=int(rng.integers(2**31)))
            obs, obs_v = su.policy_obs(raw), su.value_of(raw)
            ep_t = 0
            h = curriculum.episode_h() if curriculum else 0
        if step >= cfg.start_training:
            n = cfg.agent.batch_size
            if offline is not None:
                batch = sample_symmetric(replay, offline, n, cfg.agent.utd_ratio)
            else:
                batch = replay.sample(n * cfg.agent.utd_ratio)
            env_rewards = batch[REWARDS]
            batch[REWARDS] = batch_rewards(cfg, batch)
            want = step % 1000 == 0
            metrics = agent.update(batch, return_metrics=want) or metrics
            if want and batch.get(VALUES) is not None:  # how much of the reward the value's term is
                bonus = batch[REWARDS] - viva_reward(env_rewards, cfg.reward_shift, scale=cfg.reward_scale)
                metrics["bonus_mean"] = float(bonus.mean())
                metrics["shaping_share"] = float(bonus.abs().mean() / batch[REWARDS].abs().mean().clamp_min(1e-9))
            if step % TRIM_EVERY == 0:
                release_free_memory()
        n_eval = eval_episodes_at(cfg, step)
        if n_eval:
            ev = evaluate(learner, eval_env, n_eval, seed=10_000 + step, details=True)
            ev.update(eval_diagnostics(su, agent, ev.pop("runs")))
            ev.update(step=step, eval_episodes=n_eval, episodes=episodes, train_successes=train_successes,
                      wall_s=round((wall_before or 0.0) + time.time() - start_time, 1),
                      steps_per_s=round((step - start_step) / max(time.time() - start_time, 1e-9), 2), **metrics)
            if curriculum is not None and not cfg.jsrl.random:
                # the curriculum follows the COMBINED policy; the table, the learner alone. The random-switching
                # variant has no curriculum, so its combined policy is not evaluated.
                combined = evaluate(learner, eval_env, n_eval, seed=30_000 + step,
                                    guide=lambda o: guide.act(su.policy_obs(o)), guide_steps=curriculum.h)
                ev["jsrl_h"] = curriculum.h
                ev["jsrl_combined_success"], ev["jsrl_combined_return"] = combined["success"], combined["return"]
                curriculum.on_eval(su.score(combined))
                ev["jsrl_next_h"] = curriculum.h
            history.append(ev)
            with (out / "log.jsonl").open("a") as f:
                f.write(json.dumps(ev) + "\n")
            bar.set_postfix(success=ev["success"], ret=round(ev["return"], 2))
        if step % cfg.save_freq == 0 and step < cfg.steps:
            st = {"step": step, "history": history, "episodes": episodes, "train_successes": train_successes,
                  "rng": rng.bit_generator.state,
                  "replay_rng": replay.rng.bit_generator.state,
                  "offline_rng": offline.rng.bit_generator.state if offline is not None else None,
                  "curriculum": curriculum.state() if curriculum else None,
                  "wall_s": None if wall_before is None else wall_before + time.time() - start_time}
            _save_checkpoint(out, agent, replay, st)
        bar.update(1)
    bar.close()
    multi = multistart_eval(cfg, learner) if cfg.final_eval_starts and isinstance(cfg.env, MazeEnvConfig) else None
    metric = cfg.env.metric
    save_agent(out, agent, cfg, history[-1], su.goal_source)  # <output_dir>/agent_final/ (hub folder format)
    if recorder is not None:
        recorder.write(fps=env_fps(env), progress=cfg.progress)
    result = write_run_metrics(out, cfg, history, (wall_before or 0.0) + time.time() - start_time,
                               agent.precision.label, su.goal_source, wall_s_complete=wall_before is not None,
                               inputs=su.inputs, seeds=seeds,
                               **({"final_multistart_success": multi["success"], "multistart": multi["cells"]}
                                  if multi else {}))
    if cfg.keep_replay:
        np.savez(out / "replay.npz", **replay.state_arrays())
    shutil.rmtree(out / "checkpoint", ignore_errors=True)
    env.close()
    eval_env.close()
    print(f"{cfg.method} seed {cfg.seed}: final {metric} {result[f'final_{metric}']:.2f} "
          f"(halfway {result[f'halfway_{metric}']}), steps to success 0.8: {result['steps_to_0.8']} -> "
          f"{out / 'metrics.json'}")
    return result
