"""What an online run leaves for LeRobot and the hub: its episodes as a dataset, its agent as a model.

- `OnlineRecorder`: every finished training episode of `viva-rl --record_dataset=true` (what the env
  gave: `observation.state`, `observation.image` where it renders one, any other observation key
  `k` as `observation.k`; `action`, `next.reward` (the env's), `next.done`, `next.terminal`,
  `next.success`; with a value: `viva.value` V(s, g), `viva.next_value` V(s', g) and
  `next.viva_reward`, the reward the agent trained on, through `rl/reward.py`'s one formula), one
  frame per env step, as a LeRobot v3 dataset in `<output_dir>/online_dataset`, written with the
  toolkit's writer (lerobot's own `LeRobotDataset.create / add_frame / save_episode`) at the end of
  the run. Until then each finished episode waits in `<output_dir>/online_episodes/` as one .npz,
  written atomically; a resumed run keeps the episodes its checkpoint counts and drops the later
  ones (they are run again), so no episode is recorded twice.
- `SACRLPDPolicy`: the trained agent in the hub's folder format (`model.safetensors`, `config.json`,
  a model card `README.md`) through huggingface_hub's PyTorchModelHubMixin, like the value:
  `save_pretrained`, `from_pretrained` (a folder or a hub repo id), `push_to_hub`. config.json holds
  the agent's settings, its observation and action sizes and the run's full config, so the policy
  can be evaluated alone (`evaluate_policy`, the `viva-eval-policy` command). The weights are the
  networks and the temperature; the optimiser state stays in the run's checkpoints.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from viva_lerobot import __version__
from viva_lerobot import features as F
from viva_lerobot.errors import VivaError
from viva_lerobot.rl.agent import SACRLPD, SACRLPDConfig
from viva_lerobot.rl.pixels import PixelConfig
from viva_lerobot.rl.reward import viva_reward

log = logging.getLogger(__name__)

AGENT_DIR = "agent_final"
DATASET_DIR = "online_dataset"
EPISODES_DIR = "online_episodes"
VALUE, NEXT_VALUE, VIVA_REWARD = "viva.value", "viva.next_value", "next.viva_reward"
POLICY_TYPE = "sac_rlpd"
DEFAULT_FPS = 10  # for envs whose metadata names no render_fps
CARD_TAGS = ["viva", "sac-rlpd", "reinforcement-learning", "robotics", "LeRobot"]


# ----------------------------------------------------------------------------- the agent as a hub model
class SACRLPDPolicy(
    nn.Module,
    PyTorchModelHubMixin,
    library_name="viva-lerobot",
    tags=list(CARD_TAGS),
):
    """A trained SAC-RLPD agent: `act(obs)` (deterministic by default), `agent` (the SACRLPD itself).

    The networks are registered as submodules, so the mixin's safetensors save and load cover them."""

    def __init__(self, config: dict, device: str | torch.device = "cpu"):
        super().__init__()
        if not isinstance(config, dict) or config.get("type") != POLICY_TYPE:
            raise VivaError(f"not a saved viva-rl agent's config (type {POLICY_TYPE!r} expected)")
        self._hub_mixin_config = config  # what config.json holds (the mixin would add `device`)
        self.config = config
        shape = tuple(int(d) for d in config["obs_shape"])
        self.agent = SACRLPD(shape if len(shape) == 3 else shape[0], int(config["action_dim"]),
                             agent_config_from_dict(config["agent"]), device=device)
        a = self.agent
        self.actor, self.critic, self.target_critic = a.actor, a.critic, a.target_critic
        self.log_alpha = a.log_alpha
        if a.is_pixel:
            self.encoders, self.target_encoders = a.encoders, a.target_encoders

    @classmethod
    def from_agent(cls, agent: SACRLPD, run: dict | None = None, card: dict | None = None) -> SACRLPDPolicy:
        """A copy of `agent`'s weights; `run`: the run's config (draccus-encoded), `card`: figures for the card."""
        shape = list(agent.image_shape) if agent.is_pixel else [int(agent.obs_dim)]
        config = {"type": POLICY_TYPE, "viva_lerobot_version": __version__, "obs_shape": shape,
                  "action_dim": int(agent.action_dim), "agent": _jsonable(asdict(agent.cfg)),
                  "run": run or {}, "card": card or {}}
        policy = cls(config, device=agent.device)
        policy.agent.load_state_dict(agent.state_dict())
        return policy

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action for what the agent reads (a state, an image, or V-PTR's features; see `observer`)."""
        return self.agent.act(obs, deterministic=deterministic)

    def run_config(self):
        """The RLConfig of the run that trained this agent (settings it does not know are left out)."""
        import draccus

        from viva_lerobot.rl.config import RLConfig

        run = dict(self.config.get("run") or {})
        if not run:
            raise VivaError("this agent's config.json records no run config, so it cannot be evaluated alone")
        check_saved_run(run, "the agent's config.json")
        known = {f.name for f in fields(RLConfig)}
        try:
            return draccus.decode(RLConfig, {k: v for k, v in run.items() if k in known})
        except VivaError:
            raise
        except Exception as e:  # a saved setting of the wrong type or out of range
            raise VivaError(f"the agent's config.json: its run config does not decode ({type(e).__name__}: "
                            f"{' '.join(str(e).split())[:200]})") from e

    # --- the model card (README.md) ---
    def generate_model_card(self, *args, **kwargs):
        from huggingface_hub import ModelCard, ModelCardData

        data = ModelCardData(library_name="viva-lerobot", license="apache-2.0", tags=list(CARD_TAGS),
                             pipeline_tag="robotics")
        text = model_card_text(self.config, kwargs.get("repo_id"))
        return ModelCard(f"---\n{data.to_yaml()}\n---\n\n{text}")

    # --- loading ---
    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path, **kwargs) -> SACRLPDPolicy:
        """A folder written by save_pretrained (e.g. `<output_dir>/agent_final`) or a hub repo id."""
        kwargs.setdefault("strict", True)
        path = Path(pretrained_model_name_or_path)
        if path.is_dir():
            if not (path / "model.safetensors").exists() or not (path / "config.json").exists():
                old = " (agent_final.pt is the old pickle format: rerun, or load it with SACRLPD.from_state_dict)" \
                    if (path / "agent_final.pt").exists() or path.suffix == ".pt" else ""
                raise VivaError(f"{path} is not a saved viva-rl agent (model.safetensors and config.json expected; "
                                f"a run writes them to <output_dir>/{AGENT_DIR}/){old}")
            try:
                config = json.loads((path / "config.json").read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise VivaError(f"{path / 'config.json'}: damaged ({e}); the agent cannot be loaded") from e
            if not isinstance(config, dict) or config.get("type") != POLICY_TYPE:
                raise VivaError(f"{path / 'config.json'}: not a viva-rl agent's config (type {POLICY_TYPE!r})")
        try:
            return super().from_pretrained(pretrained_model_name_or_path, **kwargs)
        except VivaError:
            raise
        except Exception as e:  # neither a local folder nor a reachable hub repo
            raise VivaError(f"cannot load a viva-rl agent from {str(pretrained_model_name_or_path)!r}: there is no "
                            f"such local folder and the hub lookup failed ({type(e).__name__}: {e})") from e

    @classmethod
    def _from_pretrained(cls, *, model_id: str, revision=None, cache_dir=None, force_download=False,
                         local_files_only=False, token=None, map_location: str = "cpu", strict: bool = True,
                         device: str | None = None, config: dict | None = None, **kwargs) -> SACRLPDPolicy:
        from safetensors.torch import load_model

        if Path(model_id).is_dir():
            weights = Path(model_id) / "model.safetensors"
        else:
            from huggingface_hub import hf_hub_download

            weights = Path(hf_hub_download(model_id, "model.safetensors", revision=revision, cache_dir=cache_dir,
                                           force_download=force_download, local_files_only=local_files_only,
                                           token=token))
        if config is None:
            raise VivaError(f"{model_id}: no config.json, so it is not a saved viva-rl agent")
        device = device or map_location
        try:
            policy = cls(config, device=device)
        except VivaError:
            raise
        except Exception as e:  # a config.json that decodes but describes no valid agent
            raise VivaError(f"{model_id}: config.json describes no valid agent ({type(e).__name__}: {e})") from e
        try:
            load_model(policy, str(weights), strict=strict, device=str(device))
        except Exception as e:  # damaged bytes, or weights of another agent
            raise VivaError(f"{weights}: cannot load the weights ({type(e).__name__}: "
                            f"{' '.join(str(e).split())[:300]}); the file is damaged or belongs to another agent") from e
        bad = [n for n, t in policy.state_dict().items() if t.is_floating_point() and not torch.isfinite(t).all()]
        if bad:  # they would load without complaint and act NaN (as a value's are refused: icvf/model.py)
            raise VivaError(f"{weights}: the weights hold NaN or inf ({', '.join(bad[:3])}"
                            f"{', ...' if len(bad) > 3 else ''}); the agent cannot be used")
        policy.agent.target_critic.requires_grad_(False)
        return policy

    def push_to_hub(self, repo_id: str, **kwargs) -> str:
        """The mixin's upload of a save_pretrained folder (weights, config.json, the model card)."""
        kwargs.setdefault("model_card_kwargs", {"repo_id": repo_id})
        try:
            return super().push_to_hub(repo_id, **kwargs)
        except Exception as e:  # network, authentication or offline mode
            raise VivaError(
                f"push_to_hub({repo_id!r}) failed: {type(e).__name__}: {str(e).rstrip('.')}. Pushing needs network access "
                "to huggingface.co and a token (`hf auth login` or HF_TOKEN); offline, keep the folder "
                f"(<output_dir>/{AGENT_DIR}) and push it later."
            ) from e


def check_saved_run(run: dict, where: str) -> None:
    """A saved run config is data: it may name only registered choices and may make the command import nothing.

    Refused (one line naming `where`): a method that is not one of viva-rl's; an env type that is not registered;
    an `import_module` other than the registered env type's own default (an agent someone sent could otherwise
    run the top-level code of any importable module); a gymnasium id of the form `module:Env` (gymnasium imports
    that module); any `discover_packages_path`. Importing a plugin is for the person running the command, on
    its command line (docs/reliability.md)."""
    from viva_lerobot.rl.config import METHODS
    from viva_lerobot.rl.envs import EnvConfig

    method = run.get("method", "viva")
    if not isinstance(method, str) or method not in METHODS:
        raise VivaError(f"{where}: run.method={str(method)[:80]!r} is not one of {', '.join(METHODS)}")

    def plugins(x, path=""):
        if isinstance(x, dict):
            for k, v in x.items():
                if str(k) == "discover_packages_path":
                    yield f"{path}{k}"
                yield from plugins(v, f"{path}{k}.")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                yield from plugins(v, f"{path}{i}.")

    found = list(plugins(run))
    if found:
        raise VivaError(f"{where}: names a plugin package to import (run.{found[0]}); a saved config may not make a "
                        "command import code: pass --<field>.discover_packages_path yourself if you trust it")
    env = run.get("env") or {}
    if not isinstance(env, dict):
        raise VivaError(f"{where}: run.env is a {type(env).__name__}, not a table of settings")
    kind = env.get("type", "maze")
    choices = list(EnvConfig.get_known_choices())
    if kind not in choices:
        raise VivaError(f"{where}: run.env.type={str(kind)[:80]!r} is not one of {', '.join(choices)}")
    default = getattr(EnvConfig.get_choice_class(kind)(), "import_module", None)
    if env.get("import_module") not in (None, default):
        raise VivaError(f"{where}: run.env.import_module={str(env['import_module'])[:80]!r} would be imported (its code "
                        f"run) to make the env; a saved config may name only the {kind!r} env's own module "
                        f"({default!r}). Evaluate it with viva-rl on a command line of your own if you trust it")
    env_id = env.get("id")
    if env_id is not None and (not isinstance(env_id, str) or ":" in env_id):
        raise VivaError(f"{where}: run.env.id={str(env_id)[:80]!r}: an id of the form module:Env makes gymnasium "
                        "import that module; a saved config may name only registered env ids")


def agent_config_from_dict(d: dict) -> SACRLPDConfig:
    known = {f.name for f in fields(SACRLPDConfig)}
    config = {k: v for k, v in d.items() if k in known}
    config["hidden_dims"] = tuple(config.get("hidden_dims", SACRLPDConfig.hidden_dims))
    if isinstance(config.get("pixels"), dict):
        pixel_known = {f.name for f in fields(PixelConfig)}
        config["pixels"] = PixelConfig(**{k: v for k, v in config["pixels"].items() if k in pixel_known})
    return SACRLPDConfig(**config)


def _jsonable(x):
    return json.loads(json.dumps(x, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def save_agent(out: Path, agent: SACRLPD, cfg, final: dict | None = None, goal: str | None = None) -> Path:
    """`<out>/agent_final/` in the hub's folder format, written atomically (a folder beside it, then moved)."""
    import draccus

    card = {"final": {k: final[k] for k in ("step", "success", "return", "length", "eval_episodes")
                      if final and k in final},
            "goal": goal, "online_dataset": DATASET_DIR if getattr(cfg, "record_dataset", False) else None}
    policy = SACRLPDPolicy.from_agent(agent, run=_jsonable(draccus.encode(cfg)), card=card)
    dest = Path(out) / AGENT_DIR
    tmp = dest.parent / f".{dest.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    old = dest.parent / f".{dest.name}.old-{os.getpid()}"
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)
    return dest


def model_card_text(config: dict, repo_id: str | None = None) -> str:
    run, card = config.get("run") or {}, config.get("card") or {}

    env = run.get("env") or {}
    task = env.get("id") or (f"{env.get('robot', '')}maze {env.get('maze', '')}".strip() if env.get("type") == "maze"
                             else env.get("type", "?"))
    name = repo_id or "viva-rl agent"
    ref = repr(repo_id) if repo_id else "'<output_dir>/agent_final'"
    final = card.get("final") or {}
    lines = [f"# {name}", "",
             (f"A SAC-RLPD agent trained online by `viva-rl` (viva-lerobot {config.get('viva_lerobot_version', '?')}), "
              f"method `{run.get('method', '?')}`, on the {env.get('type', '?')} task `{task}` "
              f"({run.get('steps', '?')} env steps, seed {run.get('seed', '?')})."), "",
             "## Run", "",
             (f"- observations: `{env.get('policy_obs', '?')}` of shape {config.get('obs_shape')}; "
              f"actions: {config.get('action_dim')} in [-1, 1]"),
             f"- episode length: {env.get('episode_length', '?')}"]
    if run.get("method") in ("viva", "vptr"):
        lines.append(f"- frozen value: `{(run.get('value') or {}).get('path')}`")
    if run.get("method") == "viva":
        lines.append(f"- reward: `{run.get('reward_form')}` form, beta {run.get('beta')}, scale "
                     f"{run.get('reward_scale')}, shift {run.get('reward_shift')}; goal: {card.get('goal')}")
    if (run.get("dataset") or {}).get("root"):
        lines.append(f"- prior data: `{run['dataset']['root']}`")
    if card.get("online_dataset"):
        lines.append(f"- its training episodes: the LeRobot dataset `{card['online_dataset']}` beside this folder")
    lines += ["", "## Final evaluation", ""]
    if final:
        lines.append(f"At env step {final.get('step')}, {final.get('eval_episodes')} episodes (seeds from "
                     f"{10_000 + int(final.get('step') or 0)}): success {final.get('success'):.3f}, return "
                     f"{final.get('return'):.3f}, length {final.get('length'):.1f}.")
    else:
        lines.append("Not recorded.")
    lines += ["", "## Use", "", "```python",
              "from viva_lerobot.rl.export import SACRLPDPolicy", "",
              f"policy = SACRLPDPolicy.from_pretrained({ref})",
              "action = policy.act(observation)  # deterministic: the mean action, squashed", "```", "",
              "Evaluate it alone (the run's final evaluation, the same seeds):", "", "```bash",
              f"viva-eval-policy --policy.path={repo_id or '<output_dir>/agent_final'}", "```", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- evaluation alone
class Observer:
    """What the agent reads of an env observation, as in the run (run_setup.policy_observation), without its prior
    data: V-PTR's agent reads its value's encoder, the others the task's keys."""

    def __init__(self, cfg, device: str = "cpu"):
        from viva_lerobot.rl.frozen_value import run_value

        self.cfg = cfg
        self.value = run_value(cfg, device) if cfg.method == "vptr" else None

    def __call__(self, obs: dict) -> np.ndarray:
        from viva_lerobot.rl.run_setup import policy_observation

        return policy_observation(self.cfg, self.value, obs)


def _saved_agent_env(policy: SACRLPDPolicy, device: str, render: bool = False):
    """(the run's config, the agent acting on env observations, the run's env) for a saved agent. The env renders
    when the agent reads images (as the run did) or when `render`."""
    cfg = policy.run_config()
    cfg.env.check()
    observe = Observer(cfg, device)
    env = cfg.env.make()
    if hasattr(env.unwrapped, "render_images"):
        env.unwrapped.render_images = render or cfg.env.policy_obs == "image" or cfg.method == "vptr"

    def learner(o):
        return policy.act(observe(o))

    return cfg, learner, env


def evaluate_policy(policy: SACRLPDPolicy, episodes: int | None = None, seed: int | None = None,
                    device: str = "cpu", final_eval_starts: int | None = None) -> dict:
    """The run's final evaluation of a saved agent: `episodes` (default the run's eval_episodes) deterministic
    episodes seeded from `seed` (default 10_000 + the run's steps, as the run's own final evaluation)."""
    from viva_lerobot.rl.envs import MazeEnvConfig
    from viva_lerobot.rl.evaluation import evaluate, multistart_eval

    cfg, learner, env = _saved_agent_env(policy, device)
    episodes = episodes or cfg.eval_episodes
    seed = 10_000 + cfg.steps if seed is None else seed
    try:
        ev = evaluate(learner, env, episodes, seed)
    finally:
        env.close()
    out = {"method": cfg.method, "env": cfg.env.type, "metric": cfg.env.metric, "episodes": episodes, "seed": seed, **ev}
    starts = cfg.final_eval_starts if final_eval_starts is None else final_eval_starts
    if starts and isinstance(cfg.env, MazeEnvConfig):
        multi = multistart_eval(dataclasses.replace(cfg, final_eval_starts=starts), learner)
        out["multistart_success"], out["multistart"] = multi["success"], multi["cells"]
    return out


TRACE_FILE, TRACE_VIDEO = "trace.json", "episode.mp4"


def trace_policy(policy: SACRLPDPolicy, out_dir: str | Path, seed: int | None = None, device: str = "cpu") -> dict:
    """One episode of a saved agent step by step, to see why it scores what it scores (`viva-eval-policy
    --trace_dir`): `<out_dir>/trace.json` with each step's reward and the env's info numbers (Franka Kitchen:
    task_error, the distance the success test thresholds; COG: the *_success flags) and, for a viva agent, V(s_t, g)
    of its frozen value toward its goal at each step's observation (s_0 .. s_T), the shaping the agent learned
    from; and, where the env renders (the value's images or any `image`), `<out_dir>/episode.mp4`: each frame
    beside that V curve (`curve_video.py`; viva agents only, the curve is V). The episode is the first of the
    run's final evaluation by default (seed 10_000 + steps), the same actions, so its return is that episode's."""
    from viva_lerobot.rl.evaluation import run_episode
    from viva_lerobot.rl.frozen_value import run_value
    from viva_lerobot.rl.run_setup import run_goal

    cfg = policy.run_config()
    value = goal = None
    if cfg.method == "viva" and cfg.value.path is not None:
        value = run_value(cfg, device)
        goal, goal_source = run_goal(cfg, value, lambda: _prior_states(cfg))
    # With a value, render every step: the frames for the video and an image value's input (a state agent
    # still reads the state); without one, only what the agent reads, as in the run.
    cfg, learner, env = _saved_agent_env(policy, device, render=value is not None)
    seed = 10_000 + cfg.steps if seed is None else seed
    try:
        ep = run_episode(env, learner, seed, record=True)
    finally:
        env.close()
    observations = [o for o, _ in ep["trajectory"]] + [ep["final_obs"]]
    values = None
    if value is not None:
        values = value.values(np.stack([np.asarray(o[value.kind]) for o in observations]), goal).astype(float)
    steps = [{"t": t + 1, **s} for t, s in enumerate(ep["steps"])]
    out = {"method": cfg.method, "env": cfg.env.type, "seed": seed, "success": ep["success"], "return": ep["return"],
           "length": ep["length"], "steps": steps}
    if values is not None:
        out.update(goal=goal_source, value_path=str(cfg.value.path), values=[round(float(v), 4) for v in values])
    from viva_lerobot.outputs import record_outputs, write_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frame_key = value.kind if value is not None and value.kind == "image" else "image"
    written = [TRACE_FILE]
    if values is not None and all(frame_key in o for o in observations):
        from viva_lerobot.curve_video import write_value_video

        fps = (getattr(env.unwrapped, "metadata", None) or {}).get("render_fps") or DEFAULT_FPS
        write_value_video(out_dir / TRACE_VIDEO, np.stack([np.asarray(o[frame_key]) for o in observations]),  # atomic
                          values, fps=fps, title=f"{cfg.method} agent, seed {seed}: return {ep['return']:g}")
        out["video"] = TRACE_VIDEO  # beside trace.json
        written.append(TRACE_VIDEO)
    write_atomic(out_dir / TRACE_FILE, json.dumps(out, indent=1))
    record_outputs(out_dir, "viva-eval-policy", written)
    return out


def _prior_states(cfg) -> np.ndarray | None:
    """The run's prior data's states (a maze goal without --goal.*: the state nearest the goal cell), or None."""
    if not cfg.dataset.root:
        return None
    from viva_lerobot.data.index import EpisodeIndex

    index = EpisodeIndex([Path(cfg.dataset.root)], keys=[F.OBS_STATE], progress=False)
    return index.get(F.OBS_STATE, np.arange(index.num_frames))


# ----------------------------------------------------------------------------- recording the online episodes
class OnlineRecorder:
    """Finished training episodes -> `<out>/online_dataset` (a LeRobot dataset) at the end of the run.

    `keep`: the finished episodes a resumed run's checkpoint counts; files of later ones are removed."""

    def __init__(self, out: Path, cfg, keep: int = 0):
        self.cfg = cfg
        self.work = Path(out) / EPISODES_DIR
        self.root = Path(out) / DATASET_DIR
        self.work.mkdir(parents=True, exist_ok=True)
        for p in self.work.iterdir():
            number = _episode_number(p)
            if number is None or number >= keep:  # a later episode (it is run again) or a half-written file
                p.unlink()
        missing = [k for k in range(keep) if not (self.work / _episode_name(k)).exists()]
        if missing:
            raise VivaError(f"{self.work}: the checkpoint counts {keep} finished episodes but episode files "
                            f"{missing[:3]} are missing; the online dataset would lack them (start the run over, "
                            "or resume with --record_dataset=false)")
        self.count = keep
        self.rows: list[tuple] = []

    def step(self, raw: dict, action, reward: float, terminated: bool, truncated: bool, info: dict,
             value: float | None = None, next_value: float | None = None) -> None:
        """One env step from observation `raw`; the episode is written out when it ends."""
        obs = {k: np.array(v, copy=True) for k, v in raw.items()}
        self.rows.append((obs, np.asarray(action, np.float32).copy(), float(reward), bool(terminated),
                          bool(info.get("success", terminated)), value, next_value))
        if terminated or truncated:
            self._finish()

    def _finish(self) -> None:
        rows, self.rows = self.rows, []
        T = len(rows)
        frames = {}
        for k in rows[0][0]:
            x = np.stack([r[0][k] for r in rows])
            frames[_obs_key(k)] = x if x.dtype == np.uint8 and x.ndim == 4 else x.reshape(T, -1).astype(np.float32)
        frames[F.ACTION] = np.stack([r[1] for r in rows]).reshape(T, -1)
        rewards = np.asarray([r[2] for r in rows], np.float32)
        terminals = np.asarray([r[3] for r in rows], bool)
        frames[F.REWARD] = rewards.reshape(T, 1)
        done = np.zeros((T, 1), bool)
        done[-1] = True
        frames[F.DONE], frames[F.TERMINAL] = done, terminals.reshape(T, 1)
        frames[F.SUCCESS] = np.asarray([r[4] for r in rows], bool).reshape(T, 1)
        if rows[0][5] is not None:  # the frozen values the run stored, and the reward the agent trained on
            cfg = self.cfg
            v = np.asarray([r[5] for r in rows], np.float32)
            v_next = np.asarray([r[6] for r in rows], np.float32)
            shaped = viva_reward(torch.from_numpy(rewards), cfg.reward_shift, cfg.beta, cfg.reward_form,
                                 cfg.shaping_gamma(), torch.from_numpy(v), torch.from_numpy(v_next), cfg.reward_scale,
                                 cfg.value_of,
                                 masks=torch.from_numpy(1.0 - terminals.astype(np.float32))
                                 if cfg.terminal_potential else None)
            frames[VALUE], frames[NEXT_VALUE] = v.reshape(T, 1), v_next.reshape(T, 1)
            frames[VIVA_REWARD] = shaped.numpy().astype(np.float32).reshape(T, 1)
        final = self.work / _episode_name(self.count)
        tmp = self.work / f".{final.name}.tmp"
        with tmp.open("wb") as f:
            np.savez(f, **frames)
        os.replace(tmp, final)
        self.count += 1

    def write(self, fps: int | None = None, task: str | None = None, progress: bool = False) -> Path | None:
        """The dataset of every finished episode (None, with a warning, when no episode finished)."""
        from viva_lerobot.data.episodes import Episode, NoEpisodes, Provenance
        from viva_lerobot.data.writer import write_dataset

        files = [self.work / _episode_name(k) for k in range(self.count)]
        if not files:
            log.warning("no training episode finished: no %s written", self.root)
            shutil.rmtree(self.work, ignore_errors=True)
            return None
        with np.load(files[0]) as z:
            features = {k: _feature(z[k]) for k in z.files}
        cfg = self.cfg
        task = task or _task_name(cfg.env)

        def episodes():
            for k, p in enumerate(files):
                with np.load(p) as z:
                    yield Episode(frames={key: z[key] for key in z.files}, task=task,
                                  source=f"viva-rl training episode {k}")

        import draccus

        prov = Provenance(converter="viva-rl (online episodes)",
                          extra={"method": cfg.method, "seed": cfg.seed, "env": _jsonable(draccus.encode(cfg.env)),
                                 "value_dir": str(cfg.value.path) if cfg.value.path else None,
                                 "columns": {VALUE: "V(s, g) of the frame, as the run stored it",
                                             NEXT_VALUE: "V(s', g) of the next observation",
                                             VIVA_REWARD: "the reward the agent trained on (rl/reward.py)",
                                             F.REWARD: "the env's reward"}},
                          config=_jsonable(draccus.encode(cfg)))
        try:
            write_dataset(episodes(), repo_id=f"viva-rl/{cfg.method}-seed{cfg.seed}", root=self.root,
                          fps=fps or DEFAULT_FPS, features=features, provenance=prov, overwrite=True,
                          progress=progress, total=len(files), robot_type=_task_name(cfg.env))
        except NoEpisodes:
            return None
        shutil.rmtree(self.work, ignore_errors=True)
        return self.root


def env_fps(env) -> int:
    """Env steps per second: 1 / the simulator's step (MuJoCo's dt; the mazes' robot env holds it, as the
    converters' maze data have it: PointMaze 100, AntMaze 20), else the env's render_fps, else DEFAULT_FPS."""
    u = env.unwrapped
    for sim in (u, getattr(u, "point_env", None), getattr(u, "ant_env", None)):
        dt = getattr(sim, "dt", None)
        if isinstance(dt, (int, float)) and dt > 0:
            return max(1, round(1 / dt))
    fps = (getattr(u, "metadata", None) or {}).get("render_fps")
    return int(fps) if fps else DEFAULT_FPS


def _task_name(env_cfg) -> str:
    if getattr(env_cfg, "id", None):
        return str(env_cfg.id)
    if env_cfg.type == "maze":
        return f"{env_cfg.robot}maze_{env_cfg.maze}"
    return getattr(env_cfg, "task", None) or env_cfg.type


def _obs_key(env_key: str) -> str:
    from viva_lerobot.rl.envs import dataset_key

    return dataset_key(env_key)


def _feature(x: np.ndarray) -> dict:
    if x.dtype == np.uint8 and x.ndim == 4:
        return F.image_feature(x.shape[1], x.shape[2], video=False)
    dtype = "bool" if x.dtype == np.bool_ else "float32"
    return F.vector_feature(int(np.prod(x.shape[1:])), dtype=dtype)


def _episode_name(k: int) -> str:
    return f"episode_{k:06d}.npz"


def _episode_number(p: Path) -> int | None:
    stem = p.name
    if not (stem.startswith("episode_") and stem.endswith(".npz")):
        return None
    digits = stem[len("episode_"):-len(".npz")]
    return int(digits) if digits.isdigit() else None
