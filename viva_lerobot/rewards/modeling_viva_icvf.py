"""`VivaICVFRewardModel`: a value trained by `viva-train`, as a LeRobot reward model.

    import viva_lerobot.rewards  # registers `viva_icvf` with lerobot
    from lerobot.rewards import make_reward_model, make_reward_model_config, make_reward_pre_post_processors

    cfg = make_reward_model_config("viva_icvf", value_path="outputs/icvf/run/final",
                                   goal_state=[7.0, 9.0, 0.0, 0.0], beta=0.5, device="cpu")
    reward_model = make_reward_model(cfg)
    pre, post = make_reward_pre_post_processors(cfg)
    rewards = post(reward_model.compute_reward(pre(batch)))   # (B,)

`compute_reward` reads LeRobot batches: the value's key (`observation.state`, or an image key
after the pre-processor made it uint8 (H, W, 3)) as (B, *obs) for s, or (B, 2, *obs) for
[s, s'] (what LeRobot's dataset gives with the config's `observation_delta_indices`), and the
reward column `next.reward`. The reward is `viva_lerobot.rl.reward.viva_reward`, the formula
`viva-rl` uses.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.rewards import RewardModelConfig
from lerobot.rewards.pretrained import PreTrainedRewardModel
from safetensors.torch import save_model
from torch import Tensor

from viva_lerobot import cameras
from viva_lerobot.errors import VivaError
from viva_lerobot.features import is_image_key
from viva_lerobot.files import read_json_object
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.rewards.configuration_viva_icvf import CHOICE_NAME, VivaICVFConfig
from viva_lerobot.rewards.processor_viva_icvf import images_to_uint8
from viva_lerobot.rl.reward import viva_reward

GOAL_OPTIONS = ("goal_state", "goal_image", "goal_image_resize_short", "goal_image_crop", "goal_dataset_root",
                "goal_dataset_repo_id")


class VivaICVFRewardModel(PreTrainedRewardModel):
    config_class = VivaICVFConfig
    name = CHOICE_NAME

    def __init__(self, config: VivaICVFConfig, dataset_stats=None, dataset_meta=None, **kwargs):
        """`dataset_stats` / `dataset_meta` (what lerobot's factory may pass) are not used: the value
        carries its own normalisation."""
        super().__init__(config)
        config.check()
        self.value = _build_value(config)
        self.value.requires_grad_(False)
        self.value.eval()
        self.obs_key = config.obs_key or self.value.config.obs_key
        if self.obs_key is None:
            raise VivaError("viva_icvf: the value does not name its observation key; set obs_key")
        self.obs_shape = tuple(self.value.config.obs_shape)
        dtype = torch.uint8 if self.value.is_image else torch.float32
        if config.goal_sources():
            goal = resolve_goal(config, self.value, self.obs_key)
        elif config.goal_in_weights:
            goal = torch.zeros(self.obs_shape, dtype=dtype)  # filled in by from_pretrained
        else:
            raise VivaError("viva_icvf needs a goal: goal_state=[...], goal_image=FILE or goal_dataset_root=DIR "
                            "(with goal_episode / goal_frame)")
        self.register_buffer("goal", goal)

    # --- the reward -----------------------------------------------------------------------------
    @torch.no_grad()
    def values(self, obs: Tensor) -> Tensor:
        """V(s, g) of a stack of observations (B, *obs) toward the goal: (B,) float32."""
        return self.value.value(obs, self.goal[None]).float()

    def frames(self, obs) -> tuple[Tensor, Tensor | None]:
        """The value's observations (s) or [s, s'] of a batch entry, as the value reads them: (B, *obs)
        for s, or (B, 2, *obs) for [s, ..., s'] stacked on dim 1 (LeRobot's delta indices); one
        unbatched observation is a batch of 1. Images become uint8 (H, W, 3), on the model's device."""
        obs = torch.as_tensor(obs)
        if self.value.is_image:
            obs = images_to_uint8(obs)  # a no-op after the pre-processor
        obs = obs.to(self.goal.device)
        n = len(self.obs_shape)
        if obs.dim() == n:
            obs = obs[None]
        if obs.dim() == n + 2:  # [s, ..., s'] stacked on dim 1 (LeRobot's delta indices)
            s, s_next = obs[:, 0], obs[:, -1]
        elif obs.dim() == n + 1:
            s, s_next = obs, None
        else:
            raise VivaError(f"viva_icvf: {self.obs_key!r} has shape {tuple(obs.shape)}; expected (B, *{self.obs_shape}) "
                            f"or (B, 2, *{self.obs_shape})")
        if tuple(s.shape[1:]) != self.obs_shape:
            raise VivaError(f"viva_icvf: {self.obs_key!r} frames have shape {tuple(s.shape[1:])} but the value reads "
                            f"{self.obs_shape}")
        return s, s_next

    @torch.no_grad()
    def frame_values(self, obs) -> Tensor:
        """V(s, g) of observations as a LeRobot batch or transition holds them (float (C, H, W) images in
        [0, 1] or uint8 (H, W, 3); states), with or without a batch dimension: (B,) float32."""
        s, s_next = self.frames(obs)
        if s_next is not None:
            raise VivaError(f"viva_icvf: {self.obs_key!r} holds [s, s'] stacks {tuple(torch.as_tensor(obs).shape)}; "
                            "frame_values takes single frames")
        return self.values(s)

    @torch.no_grad()
    def compute_reward(self, batch: dict[str, Tensor]) -> Tensor:
        if not cameras.has(batch, self.obs_key):
            raise VivaError(f"viva_icvf: the batch has no {self.obs_key!r} (it has {sorted(batch)})")
        s, s_next = self.frames(cameras.read(batch, self.obs_key))  # several cameras: side by side
        b = s.shape[0]
        cfg = self.config
        if cfg.reward_form == "potential" and s_next is None:
            raise VivaError("viva_icvf: reward_form=potential needs s' in the batch: build the dataset with "
                            "delta_timestamps=resolve_delta_timestamps(cfg, meta) (the config's observation_delta_indices) "
                            "or stack [s, s'] on dim 1 (VivaICVFRewardModel.transition_batch)")
        v = self.values(s)
        v_next = self.values(s_next) if cfg.reward_form == "potential" else None
        return viva_reward(self._env_reward(batch, b), cfg.reward_shift, cfg.beta, cfg.reward_form, cfg.gamma,
                           v, v_next)

    def _env_reward(self, batch: dict, b: int) -> Tensor:
        key = self.config.reward_key
        r = batch.get(key) if key is not None else None
        if r is None:
            return torch.zeros(b, device=self.goal.device)
        r = torch.as_tensor(r, dtype=torch.float32, device=self.goal.device)
        if r.numel() == 1:
            return r.reshape(()).expand(b).clone()
        if r.numel() != b:
            raise VivaError(f"viva_icvf: {key!r} has shape {tuple(r.shape)} for a batch of {b}")
        return r.reshape(b)

    @staticmethod
    def transition_batch(state: dict[str, Tensor], next_state: dict[str, Tensor],
                         reward: Tensor | None = None) -> dict[str, Tensor]:
        """A batch for `compute_reward` from lerobot.rl's transitions (`state`, `next_state` dicts):
        every key of `state` as [s, s'] stacked on dim 1, and the reward as `next.reward`."""
        batch = {k: torch.stack([v, next_state[k]], dim=1) for k, v in state.items() if k in next_state}
        if reward is not None:
            batch["next.reward"] = reward
        return batch

    # --- saving and loading ---------------------------------------------------------------------
    def set_goal(self, goal: Tensor | np.ndarray) -> None:
        goal = torch.as_tensor(goal, dtype=self.goal.dtype)
        if tuple(goal.shape) != self.obs_shape:
            raise VivaError(f"viva_icvf: a goal of shape {tuple(goal.shape)} for a value that reads {self.obs_shape}")
        if goal.is_floating_point() and not bool(torch.isfinite(goal).all()):
            raise VivaError("viva_icvf: the goal holds NaN or inf")
        self.goal.copy_(goal)

    def _save_pretrained(self, save_directory: Path) -> None:
        """config.json (the value's architecture inside, the goal marked as saved) + model.safetensors
        (the value's weights and the goal): a saved reward model needs nothing else."""
        cfg = copy.copy(self.config)
        cfg.value_path, cfg.pretrained_path = None, None
        cfg.value_config_json = json.dumps(self.value._hub_mixin_config)
        for name in GOAL_OPTIONS:
            setattr(cfg, name, 0 if name.startswith("goal_image_") else None)
        cfg.goal_in_weights = True
        cfg._save_pretrained(save_directory)
        save_model(self, str(save_directory / "model.safetensors"))

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: VivaICVFConfig | None = None, **kwargs):
        """A folder (or hub id) written by `save_pretrained`, or directly a value written by `viva-train`
        (`<output_dir>/final`); `config` overrides the saved settings (beta, form, goal, ...)."""
        path = Path(pretrained_name_or_path)
        if path.is_dir() and _is_value_folder(path):
            cfg = copy.copy(config) if config is not None else VivaICVFConfig()
            cfg.value_path, cfg.pretrained_path = str(path), None
            model = cls(cfg, **{k: v for k, v in kwargs.items() if k in ("dataset_stats", "dataset_meta")})
            return model.to(cfg.device).eval()
        # The base class reads the choice name ("type") in config.json to pick the subclass.
        saved = RewardModelConfig.from_pretrained(pretrained_name_or_path, **_hub_kwargs(kwargs))
        if not isinstance(saved, VivaICVFConfig):
            raise VivaError(f"{pretrained_name_or_path} holds a {saved.type!r} reward model, not {CHOICE_NAME!r}")
        if config is None:
            config = saved
        else:
            config = copy.copy(config)
            config.value_config_json = saved.value_config_json
            config.goal_in_weights = saved.goal_in_weights
        override_goal = bool(config.goal_sources())
        goal_source = copy.copy(config)
        if override_goal:  # build with the saved goal's shape, then set the asked one
            for name in GOAL_OPTIONS:
                setattr(config, name, 0 if name.startswith("goal_image_") else None)
            config.goal_in_weights = True
        config.value_path = None
        kwargs.setdefault("strict", True)
        try:
            model = super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)
        except VivaError:
            raise
        except Exception as e:  # SafetensorError (damaged bytes), RuntimeError (keys or shapes that differ)
            if not path.is_dir():
                raise
            weights = path / "model.safetensors"
            raise VivaError(f"{weights}: cannot load the reward model's weights ({type(e).__name__}: "
                            f"{' '.join(str(e).split())[:300]}); the file is damaged or belongs to another "
                            "model") from e
        if override_goal:
            model.set_goal(resolve_goal(goal_source, model.value, model.obs_key))
            for name in GOAL_OPTIONS:
                setattr(model.config, name, getattr(goal_source, name))
        return model


def _hub_kwargs(kwargs: dict) -> dict:
    keys = ("force_download", "resume_download", "proxies", "token", "cache_dir", "local_files_only", "revision")
    return {k: kwargs[k] for k in keys if k in kwargs}


def _is_value_folder(path: Path) -> bool:
    """A folder written by viva-train (ICVFValue.save_pretrained), not by a reward model's save."""
    cfg = path / "config.json"
    return cfg.is_file() and read_json_object(cfg, "neither a value nor a reward model can be loaded from it").get("type") != CHOICE_NAME


def _build_value(config: VivaICVFConfig) -> ICVFValue:
    if config.value_path:
        return ICVFValue.from_pretrained(config.value_path)
    if config.value_config_json:  # a saved reward model: the weights come with it
        return ICVFValue(json.loads(config.value_config_json))
    raise VivaError("viva_icvf needs value_path=<viva-train output_dir>/final (or a hub id), or pretrained_path "
                    "of a saved viva_icvf reward model")


# --- the goal -----------------------------------------------------------------------------------


def resolve_goal(config: VivaICVFConfig, value: ICVFValue, obs_key: str) -> Tensor:
    """The goal observation as the value reads it: float32 (D,) for states, uint8 (H, W, 3) for images."""
    shape = tuple(value.config.obs_shape)
    if config.goal_state is not None:
        if value.is_image:
            raise VivaError(f"viva_icvf: goal_state given but the value reads images ({obs_key!r}); use goal_image "
                            "or goal_dataset_root")
        goal = torch.tensor(config.goal_state, dtype=torch.float32)
        if tuple(goal.shape) != shape:
            raise VivaError(f"viva_icvf: goal_state has {goal.numel()} values, the value reads {obs_key!r} of shape {shape}")
        if not bool(torch.isfinite(goal).all()):  # every reward would be NaN
            raise VivaError(f"viva_icvf: goal_state holds NaN or inf ({config.goal_state}); give finite numbers")
        return goal
    if config.goal_image is not None:
        if not value.is_image:
            raise VivaError(f"viva_icvf: goal_image given but the value reads the state {obs_key!r}; use goal_state")
        if cameras.is_composite(obs_key):
            raise VivaError(f"viva_icvf: goal_image is one picture but the value reads {len(cameras.split(obs_key))} "
                            f"cameras ({obs_key!r}); take the goal from a dataset (goal_dataset_root, goal_episode)")
        return torch.from_numpy(goal_image_array(config.goal_image, shape, config.goal_image_resize_short,
                                                 config.goal_image_crop))
    return dataset_goal(config.goal_dataset_root, config.goal_dataset_repo_id, obs_key, shape, config.goal_episode,
                        config.goal_frame)


def goal_image_array(path: str | Path, shape: tuple, resize_short: int = 0, crop: int = 0) -> np.ndarray:
    """An image file as the value's (H, W, 3) uint8 frame: optional short-side resize and center crop
    (the video converters' preprocessing), then a resize to (H, W) if the aspect ratio matches."""
    import cv2
    from PIL import Image, UnidentifiedImageError

    from viva_lerobot.converters.video_common import FrameError, preprocess
    from viva_lerobot.errors import SourceError

    h, w = shape[0], shape[1]
    try:
        with Image.open(path) as im:
            rgb = np.asarray(im.convert("RGB"))
    except (FileNotFoundError, UnidentifiedImageError, OSError) as e:
        raise SourceError(path, f"cannot read the goal image ({type(e).__name__}: {e})") from e
    try:
        rgb = preprocess(rgb, resize_short, crop, 0)
    except FrameError as e:
        raise SourceError(path, str(e)) from e
    gh, gw = rgb.shape[:2]
    if (gh, gw) != (h, w):
        if abs(gw / gh - w / h) > 0.01:
            raise SourceError(path, f"goal image is {gw}x{gh} but the value reads {w}x{h} frames (another aspect "
                              "ratio): use a frame of the same camera (goal_dataset_root), or set "
                              "goal_image_resize_short / goal_image_crop as the training data's converter did")
        rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA if gw * gh > w * h else cv2.INTER_LINEAR)
    return np.array(rgb, dtype=np.uint8, order="C")  # a writable copy (PIL's array is read-only)


def dataset_goal(root: str | None, repo_id: str | None, obs_key: str, shape: tuple, episode: int,
                 frame: int) -> Tensor:
    """Frame `frame` (negative: from the end) of episode `episode` of a LeRobot dataset, read by lerobot."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from viva_lerobot.data.local import open_local_dataset

    where = root or repo_id
    try:  # a local root is read as it is (never repaired from the hub); a hub id is downloaded
        ds = (open_local_dataset(root, repo_id) if root else LeRobotDataset(repo_id))
    except Exception as e:  # a missing folder, no network for a hub id, a broken dataset
        raise VivaError(f"viva_icvf: cannot open the goal dataset {where}: {type(e).__name__}: {e}") from e
    missing = [k for k in cameras.split(obs_key) if k not in ds.meta.features]
    if missing:
        raise VivaError(f"viva_icvf: the goal dataset {where} has no {missing[0]!r}")
    if not 0 <= episode < ds.meta.total_episodes:
        raise VivaError(f"viva_icvf: goal_episode {episode} is outside the {ds.meta.total_episodes} episodes of {where}")
    ep = ds.meta.episodes[episode]
    start, end = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    index = (end + frame) if frame < 0 else (start + frame)
    if not start <= index < end:
        raise VivaError(f"viva_icvf: goal_frame {frame} is outside episode {episode} ({end - start} frames) of {where}")
    item = ds[index]
    if is_image_key(obs_key):  # several cameras: their frames side by side, as training read them
        goal = cameras.side_by_side([images_to_uint8(item[k]) for k in cameras.split(obs_key)])
    else:
        goal = torch.as_tensor(item[obs_key], dtype=torch.float32)
    if tuple(goal.shape) != shape:
        raise VivaError(f"viva_icvf: {obs_key!r} of {where} has shape {tuple(goal.shape)}, the value reads {shape}")
    return goal
