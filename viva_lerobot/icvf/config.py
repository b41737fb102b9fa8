"""Configs for ICVF value learning, in LeRobot's draccus style.

Every field can be overridden on the command line (`--icvf.discount=0.999`) and a whole config
can come from a recipe file (`--config_path=recipes/icvf_antmaze.yaml`). The model and encoder
configs are draccus choice registries, so `--model.type=multilinear` or
`--model.encoder.type=impala` selects a variant. Defaults follow the ICVF paper (Ghosh et al. 2023)
and its reference code (`icvf_release`): where the method (ViVa) and that code differ, the default is
the reference code's and the recipes set the method's.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field

import draccus

from viva_lerobot.errors import VivaError
from viva_lerobot.precision import normalize as normalize_precision

# --- encoders (one encoder, shared by s, s+ and z) ---------------------------------------------


@dataclass
class EncoderConfig(draccus.ChoiceRegistry):
    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @property
    def is_image(self) -> bool:
        return False


@EncoderConfig.register_subclass("identity")
@dataclass
class IdentityEncoderConfig(EncoderConfig):
    """The (normalised) state itself."""


@EncoderConfig.register_subclass("mlp")
@dataclass
class MLPEncoderConfig(EncoderConfig):
    """Dense -> GELU -> LayerNorm per layer, applied to the normalised state."""

    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])
    layer_norm: bool = True


@EncoderConfig.register_subclass("fourier")
@dataclass
class FourierEncoderConfig(EncoderConfig):
    """Random Fourier features of the state (Tancik et al. 2020): concat[x, sin(2 pi x B), cos(2 pi x B)]
    with a fixed B ~ N(0, scale^2) over the first `dims` state dimensions (all when None).

    A plain MLP on low-dimensional coordinates is biased toward smooth functions, and a maze value is
    not smooth: it jumps across every wall. Not in the method (which feeds the raw state); an option
    for state mazes. On PointMaze-Large it ranked worse than the raw state (docs/training.md,
    "Learning a value: `viva-train` and `viva-eval-value`"), so no recipe uses it.
    """

    num_features: int = 64
    scale: float = 1.0  # std of the frequencies, cycles per unit of the normalised state (one std of the data)
    dims: int | None = 2  # the xy position of a maze state
    seed: int = 0


@EncoderConfig.register_subclass("impala")
@dataclass
class ImpalaEncoderConfig(EncoderConfig):
    """IMPALA CNN: per stage conv3x3 -> maxpool(3, stride 2) -> residual blocks; flattened."""

    channels: list[int] = field(default_factory=lambda: [16, 32, 32])
    num_blocks: int = 2

    @property
    def is_image(self) -> bool:
        return True


@EncoderConfig.register_subclass("resnetv2_26")
@dataclass
class ResNetV2EncoderConfig(EncoderConfig):
    """BiT ResNet-v2-26: pre-activation bottlenecks, GroupNorm and weight-standardised convs,
    global average pool. `width` is the stem width (64 = BiT width factor 1)."""

    stage_sizes: list[int] = field(default_factory=lambda: [2, 2, 2, 2])
    width: int = 64
    num_groups: int = 32

    @property
    def is_image(self) -> bool:
        return True


@EncoderConfig.register_subclass("d4pg")
@dataclass
class D4PGEncoderConfig(EncoderConfig):
    """Small CNN: conv(k3, s2, valid) + ReLU per channel count, flatten -> Linear -> LayerNorm -> tanh."""

    channels: list[int] = field(default_factory=lambda: [32, 64, 128, 256])
    kernel_size: int = 3
    stride: int = 2
    latent_dim: int = 50

    @property
    def is_image(self) -> bool:
        return True


# --- value models -----------------------------------------------------------------------------

STATE_HIDDEN_DIMS = [512, 512, 512]  # the method's, for state-based mazes
IMAGE_HIDDEN_DIMS = [256, 256]  # the method's, for images


@dataclass
class ICVFModelConfig(draccus.ChoiceRegistry):
    """V(s, s+, z) with `num_heads` value heads computed as one batched computation."""

    encoder: EncoderConfig = field(default_factory=IdentityEncoderConfig)
    # None: [512, 512, 512] for state observations, [256, 256] for images (the method's sizes).
    hidden_dims: list[int] | None = None
    num_heads: int = 2
    layer_norm: bool = True  # each head's hidden layers: Dense -> GELU -> LayerNorm
    # Filled in from the data by the trainer and saved with the model, so that a loaded value
    # needs nothing else: which feature it reads and its per-frame shape ((D,) or (H, W, 3)).
    obs_key: str | None = None
    obs_shape: list[int] | None = None
    normalize_obs: bool = True  # state inputs: (x - mean) / std with dataset stats kept as buffers
    # Image values: what the encoder sees of the camera's frame, LeRobot's crop_dataset_roi convention (HIL-SERL):
    # crop [top, left, height, width] in the camera's pixels, then resize to [height, width] (bilinear, antialiased).
    # Part of the value (config.json), so every consumer (viva-rl, the reward model, the viva_reward step,
    # viva-progress, the report card) gives it the camera's own frames and sees them the same way.
    crop: list[int] | None = None
    resize: list[int] | None = None
    # A value over several cameras (obs_key `a+b`, viva_lerobot/cameras.py): each camera's (H, W, 3), filled in by the
    # trainer; `crop` then holds 4 numbers per camera (or 4 for all) and `resize` 2 per camera (or 2 for all).
    camera_shapes: list[list[int]] | None = None

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    def camera_transforms(self) -> list[tuple[list[int] | None, list[int] | None]]:
        """(crop, resize) of each camera (one camera: [(crop, resize)]), checked."""
        if (self.crop is not None or self.resize is not None) and not self.encoder.is_image:
            raise VivaError("model.crop / model.resize are for image values; this value's encoder reads a state")
        n = len(self.camera_shapes) if self.camera_shapes else 1
        out = []
        for name, values, per in (("crop", self.crop, 4), ("resize", self.resize, 2)):
            if values is None:
                out.append([None] * n)
                continue
            values = [int(v) for v in values]
            if len(values) == per:
                values = values * n
            if len(values) != per * n:
                raise VivaError(f"model.{name} takes {per} numbers ({'[top, left, height, width]' if per == 4 else '[height, width]'})"
                                f" for every camera, or {per * n} for the {n} cameras one by one; got {len(values)}")
            out.append([values[i * per:(i + 1) * per] for i in range(n)])
        for crop in out[0]:
            if crop is not None and (min(crop[2:]) < 1 or min(crop[:2]) < 0):
                raise VivaError(f"model.crop must be [top, left, height, width] with a positive size, got {crop}")
        for resize in out[1]:
            if resize is not None and min(resize) < 1:
                raise VivaError(f"model.resize must be [height, width], got {resize}")
        return list(zip(out[0], out[1]))

    def resolved_hidden_dims(self) -> list[int]:
        if self.hidden_dims is not None:
            return list(self.hidden_dims)
        return list(IMAGE_HIDDEN_DIMS if self.encoder.is_image else STATE_HIDDEN_DIMS)


@ICVFModelConfig.register_subclass("monolithic")
@dataclass
class MonolithicConfig(ICVFModelConfig):
    """The method's choice: V = MLP(concat[e(s), e(s+), e(z)]) -> 1."""


@ICVFModelConfig.register_subclass("multilinear")
@dataclass
class MultilinearConfig(ICVFModelConfig):
    """Original ICVF: V = sum(A(T(psi(z)) * phi(s)) * B(T(psi(z)) * psi(s+))), kept for the ablation."""


@ICVFModelConfig.register_subclass("quasimetric")
@dataclass
class QuasimetricConfig(ICVFModelConfig):
    """Beyond the paper: a quasimetric value (QRL, Wang et al. 2023). d(s, g) is an interval quasimetric embedding
    (IQE, Wang & Isola 2022) of phi(e(s)) and phi(e(g)), phi an MLP (`hidden_dims`) to `latent_dim`, read in
    components of `dim_per_component`; it is 0 at g = s and obeys the triangle inequality by construction, and
    need not be symmetric. Trained by `viva-train` from (s, s', g) alone with QRL's loss (`qrl`), so, like the
    ICVF, it needs no actions. V(s, g) = -(1 - discount^d) / (1 - discount): the ICVF value's units for the
    same discount (its V approximates minus the discounted count of steps), so every consumer and every beta
    reads it unchanged. OGBench's QRL: 3 x 512 LayerNorm, latent 512, 8 per component, batch 1024, random goals."""

    num_heads: int = 1  # one quasimetric (no ensemble)
    latent_dim: int = 512
    dim_per_component: int = 8
    # The discount of V's units; the trainer sets it to --icvf.discount when it makes the model.
    discount: float = 0.99

    def __post_init__(self):
        if self.num_heads != 1:
            raise VivaError(f"model.type=quasimetric has one head (a quasimetric), got num_heads={self.num_heads}")
        if self.latent_dim % self.dim_per_component:
            raise VivaError(f"model.latent_dim ({self.latent_dim}) must be a multiple of model.dim_per_component "
                            f"({self.dim_per_component})")
        if not 0.0 < self.discount < 1.0:
            raise VivaError(f"model.discount must be in (0, 1), got {self.discount}")


@dataclass
class QRLConfig:
    """QRL's loss (Wang et al. 2023, OGBench's `impls/agents/qrl.py`), for --model.type=quasimetric: push random
    pairs apart, E[100 softplus(5 - d(s, g) / 100)], subject to E[relu(d(s, s') - 1)^2] <= eps (one value step costs
    at most 1), by a Lagrange multiplier lambda = exp(log_lambda) trained by dual ascent. The goals g are the
    sampler's outcome goals: OGBench's config draws them all at random (--icvf.p_randomgoal=1)."""

    eps: float = 0.05
    init_log_lambda: float = 0.0

    def __post_init__(self):
        if not self.eps > 0:
            raise VivaError(f"qrl.eps must be positive, got {self.eps}")


def model_config_to_dict(cfg: ICVFModelConfig) -> dict:
    """A JSON-able dict that names the model and encoder types (draccus drops the outer one)."""
    return {"type": cfg.type, **draccus.encode(cfg)}


def model_config_from_dict(data: dict) -> ICVFModelConfig:
    return draccus.decode(ICVFModelConfig, data)


# --- the ICVF sampler and loss ----------------------------------------------------------------


TRAJ_GOALS = ("uniform", "geometric")


@dataclass
class ICVFConfig:
    """Sampler and loss settings (Ghosh et al. 2023). Defaults: `icvf_release`'s; recipes set the method's."""

    discount: float = 0.99
    expectile: float = 0.9  # alpha: weight on samples whose intent advantage is >= 0
    tau: float = 0.005  # Polyak rate of the target network, every step
    # Goal mixture of sample_goal(i), used for both the outcome s+ and the intent z.
    p_trajgoal: float = 0.5
    p_randomgoal: float = 0.3
    p_currgoal: float = 0.2
    p_samegoal: float = 0.5  # s+ = z with this probability, else an independent sample_goal(i)
    intent_sametraj: bool = False  # the method sets True: z is never a random goal
    reward_scale: float = 1.0
    reward_shift: float = -1.0  # r = success * scale + shift: 0 at the goal, -1 elsewhere
    no_intent: bool = False  # ablation: z is a constant and the advantage is 0
    # One value step = this many frames (s' = s + k; see sampler.py). 1: the reference.
    frame_stride: int = 1
    # How far along its trajectory a trajectory goal is: uniform on [i, end] (the reference code's) | geometric,
    # offset ~ Geometric(p = 1 - discount) value steps clipped at the episode's end (OGBench's value_geom_sample).
    traj_goal: str = "uniform"

    def __post_init__(self):
        if self.traj_goal not in TRAJ_GOALS:
            raise VivaError(f"icvf.traj_goal must be one of {', '.join(TRAJ_GOALS)}, got {self.traj_goal!r}")
        if not 0.0 < self.discount < 1.0:
            raise VivaError(f"icvf.discount must be in (0, 1), got {self.discount}")
        total = self.p_trajgoal + self.p_randomgoal + self.p_currgoal
        if abs(total - 1.0) > 1e-6 or min(self.p_trajgoal, self.p_randomgoal, self.p_currgoal) < 0:
            raise VivaError(
                f"icvf goal mixture must be non-negative and sum to 1, got p_trajgoal={self.p_trajgoal} "
                f"p_randomgoal={self.p_randomgoal} p_currgoal={self.p_currgoal} (sum {total})"
            )
        if not 0.0 <= self.p_samegoal <= 1.0:
            raise VivaError(f"icvf.p_samegoal must be in [0, 1], got {self.p_samegoal}")
        if not 0.0 < self.expectile < 1.0:
            raise VivaError(f"icvf.expectile must be in (0, 1), got {self.expectile}")


# --- training ---------------------------------------------------------------------------------


@dataclass
class DatasetConfig:
    # One LeRobot dataset folder or a list of them (mixed with `weights`).
    root: list[str] | str | None = None
    # Hub dataset id(s), used when `root` is not given (downloaded to the LeRobot cache).
    repo_id: list[str] | str | None = None
    # Sampling weight per dataset (same order as root); None: every frame equally likely.
    weights: list[float] | None = None
    # The observation the value reads; None: observation.state if present, else the only image key. Several cameras
    # as a list: one value over all of them (viva_lerobot/cameras.py: side by side, one encoder per camera).
    obs_key: list[str] | str | None = None
    cache_dir: str | None = None  # frame cache of the episode index (None: its default)
    # Several processes: each holds, caches and samples only its share of the episodes (every
    # world-th one). Random goals then come from the process's share; trajectory goals are unchanged.
    shard_by_rank: bool = False


@dataclass
class OptimizerConfig:
    """Adam, the method's settings: lr 3e-4 eps 1e-8 batch 256 for state; 6e-5 / 1.5e-4 / 64 for video."""

    lr: float = 3e-4
    eps: float = 1e-8
    batch_size: int = 256  # global: split evenly over processes
    grad_clip_norm: float | None = None


@dataclass
class EvalConfig:
    """Cheap in-training check: rank correlation of V(s_t, g) with t, g the episode's last frame;
    on maze state data also Spearman of V with minus the true distance over random pairs."""

    every: int = 0  # steps between checks; 0 turns it off
    num_episodes: int = 8
    maze_pairs: int = 1000  # random (s, g) pairs for the maze check; 0 turns it off


TRACKERS = ("tensorboard", "wandb", "none")


@dataclass
class PretrainedValueConfig:
    """The value a run starts from (`--value.path`), as `lerobot-train --policy.path` starts from a saved policy."""

    path: str | None = None  # a value (viva-train's <output_dir>/final, or a hub repo id) to fine-tune


@dataclass
class WandBConfig:
    """Weights & Biases, named as lerobot-train names it (`--wandb.enable=true`, the same as `--tracker=wandb`)."""

    enable: bool = False
    project: str = "icvf"
    entity: str | None = None
    mode: str | None = None  # online | offline | disabled (None: wandb's default, online)


@dataclass
class TrainConfig:
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    model: ICVFModelConfig = field(default_factory=MonolithicConfig)
    icvf: ICVFConfig = field(default_factory=ICVFConfig)
    qrl: QRLConfig = field(default_factory=QRLConfig)  # the loss of --model.type=quasimetric
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    steps: int = 100_000  # final step count (also when resuming)
    log_freq: int = 100  # steps between loss log lines (lerobot-train's name)
    save_freq: int = 10_000  # steps between checkpoints; a checkpoint is also written at the last step
    seed: int = 0
    output_dir: str | None = None  # None: outputs/icvf/<date>_<time>
    resume: bool = False  # continue from output_dir/checkpoints/last
    overwrite: bool = False  # replace a finished run's final/ and metrics.json in output_dir (no checkpoints)
    value: PretrainedValueConfig = field(default_factory=PretrainedValueConfig)  # a value to fine-tune
    reset_heads: bool = False  # with --value.path: keep the encoder, re-initialise the value heads
    # auto (bf16 only where the CPU has AMX / AVX512-BF16 or the GPU has bf16) | no (float32) | bf16 | fp16 (GPU)
    mixed_precision: str = "auto"
    num_workers: int = 1  # DataLoader worker processes that sample and fetch batches (0: in-process)
    crop_padding: int = 0  # images: random crop with this much edge padding, per image (0: off)
    tracker: str = "tensorboard"  # tensorboard | wandb (= --wandb.enable=true) | none
    wandb: WandBConfig = field(default_factory=WandBConfig)
    torch_threads: int | None = None  # intra-op threads of the training process (None: torch's default)
    # None: accelerate's choice, the GPU when there is one (cuda, else mps), else cpu; cpu: the CPU even then.
    device: str | None = None

    def __post_init__(self):
        self.mixed_precision = normalize_precision(self.mixed_precision, "mixed_precision")
        if self.device in ("", "auto"):
            self.device = None
        if self.tracker not in TRACKERS:
            raise VivaError(f"tracker must be one of {TRACKERS}, got {self.tracker!r}")
        # One setting, two names: --wandb.enable=true (LeRobot's) is --tracker=wandb.
        if self.wandb.enable:
            self.tracker = "wandb"
        self.wandb.enable = self.tracker == "wandb"
        for name in ("steps", "log_freq", "save_freq"):
            if getattr(self, name) <= 0:
                raise VivaError(f"{name} must be positive, got {getattr(self, name)}")
        if self.reset_heads and self.value.path is None:
            raise VivaError("reset_heads=true needs --value.path=<pretrained value>")
        if self.output_dir is None:
            self.output_dir = f"outputs/icvf/{dt.datetime.now():%Y-%m-%d_%H-%M-%S}"

