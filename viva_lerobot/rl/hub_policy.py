"""A trained SAC-RLPD agent in the hub's folder format (`SACRLPDPolicy`: `model.safetensors`, `config.json`, a model
card `README.md`), through huggingface_hub's PyTorchModelHubMixin like the value: `save_pretrained`, `from_pretrained`
(a folder or a hub repo id), `push_to_hub`. config.json holds the agent's settings, its observation and action
sizes and the run's full config, which a saved agent's evaluation reads back as data (`check_saved_run`). The
weights are the networks and the temperature; the optimiser state stays in the run's checkpoints."""

from __future__ import annotations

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
from viva_lerobot.errors import VivaError
from viva_lerobot.files import jsonable
from viva_lerobot.rl.agent import SACRLPD, SACRLPDConfig
from viva_lerobot.rl.online_recorder import DATASET_DIR
from viva_lerobot.rl.pixels import PixelConfig

log = logging.getLogger(__name__)

AGENT_DIR = "agent_final"
POLICY_TYPE = "sac_rlpd"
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
                  "action_dim": int(agent.action_dim), "agent": jsonable(asdict(agent.cfg)),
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


def save_agent(out: Path, agent: SACRLPD, cfg, final: dict | None = None, goal: str | None = None) -> Path:
    """`<out>/agent_final/` in the hub's folder format, written atomically (a folder beside it, then moved)."""
    import draccus

    card = {"final": {k: final[k] for k in ("step", "success", "return", "length", "eval_episodes")
                      if final and k in final},
            "goal": goal, "online_dataset": DATASET_DIR if getattr(cfg, "record_dataset", False) else None}
    policy = SACRLPDPolicy.from_agent(agent, run=jsonable(draccus.encode(cfg)), card=card)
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
              "from viva_lerobot.rl.hub_policy import SACRLPDPolicy", "",
              f"policy = SACRLPDPolicy.from_pretrained({ref})",
              "action = policy.act(observation)  # deterministic: the mean action, squashed", "```", "",
              "Evaluate it alone (the run's final evaluation, the same seeds):", "", "```bash",
              f"viva-eval-policy --policy.path={repo_id or '<output_dir>/agent_final'}", "```", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- evaluation alone
