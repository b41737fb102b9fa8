"""The intent-conditioned value V(s, s+, z) and the frozen value V(s, g) = mean_k V_k(s, g, g).

The value heads are an ensemble computed as ONE batched computation: every layer keeps its
weights stacked as (K, in, out) and runs as one batched matmul over the heads, so there is no
Python loop over heads.

Saved in the hub's folder format (config.json + model.safetensors) through
huggingface_hub's PyTorchModelHubMixin, with the weights' sha256 in checksums.json (checked when a
local folder is loaded). The state normalisation (dataset mean and std) is a pair
of buffers inside the model, so a loaded value needs nothing else.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from viva_lerobot.errors import VivaError
from viva_lerobot.features import is_image_key
from viva_lerobot.files import read_json_object, sha256_of
from viva_lerobot.icvf.config import ICVFModelConfig, model_config_from_dict, model_config_to_dict
from viva_lerobot.icvf.encoders import (
    GELU_APPROXIMATE,
    LAYER_NORM_EPS,
    CameraEncoders,
    ImageTransform,
    make_encoder,
)
from viva_lerobot.ops import batched_matvec

MIN_OBS_STD = 1e-3  # floor of the per-dimension std used to normalise state inputs
WEIGHTS_FILE = "model.safetensors"
CHECKSUMS_FILE = "checksums.json"  # {"model.safetensors": sha256}, written by save_pretrained


def check_weights_checksum(folder: Path) -> None:
    """VivaError naming the weights when their sha256 differs from the one save_pretrained wrote
    (a folder without checksums.json, written before there were any, is not checked)."""
    sums_path = Path(folder) / CHECKSUMS_FILE
    if not sums_path.exists():
        return
    digest = read_json_object(sums_path, "the value's checksums cannot be read").get(WEIGHTS_FILE)
    weights = Path(folder) / WEIGHTS_FILE
    if isinstance(digest, str) and sha256_of(weights) != digest:
        raise VivaError(f"{weights}: damaged (its sha256 differs from the one in {CHECKSUMS_FILE}, written with it); "
                        "the value cannot be loaded")

# --- batched ensemble layers ------------------------------------------------------------------


class EnsembleLinear(nn.Module):
    """K independent Linear layers, weights stacked as (K, in, out), Xavier-uniform per head."""

    def __init__(self, num_heads: int, in_dim: int, out_dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_heads, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(num_heads, 1, out_dim))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        _, fan_in, fan_out = self.weight.shape
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, in) shared by every head, or (K, B, in) one input per head -> (K, B, out)."""
        if x.dim() == 2:  # the same input for every head (a broadcast view, no copy)
            x = x.expand(self.weight.shape[0], *x.shape)
        elif self.weight.shape[-1] == 1:  # the value output: one matrix-vector product per head (ops.py)
            return batched_matvec(x, self.weight) + self.bias
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm with its own scale and offset per head, (K, 1, features)."""

    def __init__(self, num_heads: int, features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_heads, 1, features))
        self.bias = nn.Parameter(torch.zeros(num_heads, 1, features))

    def reset_parameters(self) -> None:
        nn.init.ones_(self.weight)
        nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # In x's dtype: under bf16 autocast the hidden activations stay bf16 (layer_norm still
        # accumulates in float32) rather than making a float32 round trip at every layer.
        with torch.autocast(device_type=x.device.type, enabled=False):
            normed = F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS)
            return torch.addcmul(self.bias.to(x.dtype), normed, self.weight.to(x.dtype))


def full_precision(fn, *xs: torch.Tensor) -> torch.Tensor:
    """fn(*xs) in float32 even under bf16/fp16 autocast: the value outputs are never rounded to
    16 bits (at V ~ -100, bf16 would only resolve steps of 0.5)."""
    with torch.autocast(device_type=xs[0].device.type, enabled=False):
        return fn(*(x.float() for x in xs))


class EnsembleMLP(nn.Module):
    """K MLPs as one computation; layers Dense -> GELU -> LayerNorm (the reference's LayerNormMLP).

    With `fp32_output` the last Dense layer runs in float32 under mixed precision."""

    def __init__(self, num_heads: int, in_dim: int, dims: list[int], layer_norm: bool = True,
                 activate_final: bool = False, fp32_output: bool = False):
        super().__init__()
        self.linears = nn.ModuleList(
            EnsembleLinear(num_heads, d_in, d_out) for d_in, d_out in zip([in_dim, *dims[:-1]], dims)
        )
        n_activated = len(dims) if activate_final else len(dims) - 1
        self.norms = nn.ModuleList(
            EnsembleLayerNorm(num_heads, d) if layer_norm else nn.Identity() for d in dims[:n_activated]
        )
        self.fp32_output = fp32_output

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in) or (K, B, in) -> (K, B, dims[-1])."""
        last = len(self.linears) - 1
        for i, linear in enumerate(self.linears):
            x = full_precision(linear, x) if (i == last and self.fp32_output) else linear(x)
            if i < len(self.norms):
                x = self.norms[i](F.gelu(x, approximate=GELU_APPROXIMATE))
        return x


# --- the two value parameterisations (on encoder outputs) ---------------------------------------


class MonolithicHeads(nn.Module):
    """V_k = MLP_k(concat[e(s), e(s+), e(z)]) -> 1 (the method's choice)."""

    def __init__(self, num_heads: int, emb_dim: int, hidden_dims: list[int], layer_norm: bool):
        super().__init__()
        self.mlp = EnsembleMLP(num_heads, 3 * emb_dim, [*hidden_dims, 1], layer_norm, activate_final=False,
                               fp32_output=True)

    def forward(self, e_s: torch.Tensor, e_plus: torch.Tensor, e_z: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([e_s, e_plus, e_z], dim=-1)).squeeze(-1)


class MultilinearHeads(nn.Module):
    """V_k = sum(A_k(T_k * phi_k(s)) * B_k(T_k * psi_k(s+))), T_k = MLP_T(psi_k(z)) (original ICVF)."""

    def __init__(self, num_heads: int, emb_dim: int, hidden_dims: list[int], layer_norm: bool):
        super().__init__()
        d = hidden_dims[-1]
        self.phi = EnsembleMLP(num_heads, emb_dim, hidden_dims, layer_norm, activate_final=True)
        self.psi = EnsembleMLP(num_heads, emb_dim, hidden_dims, layer_norm, activate_final=True)  # outcome and intent
        self.T = EnsembleMLP(num_heads, d, hidden_dims, layer_norm, activate_final=True)
        self.A = EnsembleLinear(num_heads, d, d)
        self.B = EnsembleLinear(num_heads, d, d)

    def forward(self, e_s: torch.Tensor, e_plus: torch.Tensor, e_z: torch.Tensor) -> torch.Tensor:
        phi = self.phi(e_s)
        psi, z_emb = self.psi(torch.cat([e_plus, e_z])).split(e_plus.shape[0], dim=1)  # psi shared
        return full_precision(self._bilinear, self.T(z_emb), phi, psi)

    def _bilinear(self, t: torch.Tensor, phi: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
        return (self.A(t * phi) * self.B(t * psi)).sum(-1)


def iqe(x: torch.Tensor, y: torch.Tensor, dim_per_component: int) -> torch.Tensor:
    """The interval quasimetric embedding's per-component distances (Wang & Isola 2022), (..., C).

    x, y: (..., C * n) latents read as C components of n coordinates. In a component, each coordinate j gives the
    interval [x_j, y_j] when x_j < y_j (none otherwise), and the component's distance is the length of the union
    of those intervals: 0 when y = x, and at most d(x, z) + d(z, y) since [x_j, y_j] lies inside [x_j, z_j] and
    [z_j, y_j] for every z; not symmetric. The union is measured by sorting the 2n endpoints and summing the gaps
    where at least one interval is open (a start counts +1, an end -1, for valid intervals only).
    Written here, not imported: torchqmet (the IQE authors' package) is not on PyPI."""
    n = dim_per_component
    x = x.reshape(*x.shape[:-1], -1, n)
    y = y.reshape(*y.shape[:-1], -1, n)
    x, y = torch.broadcast_tensors(x, y)
    valid = (x < y).to(x.dtype)
    points = torch.cat([x, y], dim=-1)  # (..., C, 2n)
    steps = torch.cat([valid, -valid], dim=-1)  # +1 at a valid interval's start, -1 at its end
    order = points.argsort(dim=-1)
    sorted_points = points.gather(-1, order)
    open_after = steps.gather(-1, order).cumsum(-1)  # intervals open just after each sorted endpoint
    gaps = sorted_points[..., 1:] - sorted_points[..., :-1]
    return (gaps * (open_after[..., :-1] > 0.5).to(gaps.dtype)).sum(-1)


class QuasimetricHeads(nn.Module):
    """d(s, g) = alpha * mean_c IQE_c + (1 - alpha) * max_c IQE_c of phi(e(s)), phi(e(g)) (alpha = sigmoid of a learnt
    scalar, as QRL's IQE head), and V(s, g) in the ICVF value's units: -(1 - discount^d) / (1 - discount).
    forward(e_s, e_plus, e_z) -> (1, B), V(s, s+) whatever z (a quasimetric has no intent), so V(s, g, g) is V(s, g)
    for every consumer. `log_lambda` is QRL's Lagrange multiplier (a training variable, kept with the weights)."""

    def __init__(self, emb_dim: int, hidden_dims: list[int], layer_norm: bool, latent_dim: int,
                 dim_per_component: int, discount: float):
        super().__init__()
        self.phi = EnsembleMLP(1, emb_dim, [*hidden_dims, latent_dim], layer_norm, activate_final=False,
                               fp32_output=True)
        self.raw_alpha = nn.Parameter(torch.zeros(()))
        self.log_lambda = nn.Parameter(torch.zeros(()))
        self.dim_per_component = dim_per_component
        self.discount = discount

    def latent(self, e: torch.Tensor) -> torch.Tensor:
        return self.phi(e)[0].float()  # (B, latent), the IQE in float32 (sorting bf16 ties would lose gaps)

    def distance_of_latents(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        with torch.autocast(device_type=a.device.type, enabled=False):
            comps = iqe(a.float(), b.float(), self.dim_per_component)
            alpha = torch.sigmoid(self.raw_alpha.float())
            return alpha * comps.mean(-1) + (1 - alpha) * comps.amax(-1)

    def distance(self, e_s: torch.Tensor, e_g: torch.Tensor) -> torch.Tensor:
        """d(s, g) >= 0 in value steps, (B,)."""
        return self.distance_of_latents(self.latent(e_s), self.latent(e_g))

    def value_of_distance(self, d: torch.Tensor) -> torch.Tensor:
        g = self.discount
        return -(1.0 - torch.pow(torch.as_tensor(g, dtype=d.dtype, device=d.device), d)) / (1.0 - g)

    def forward(self, e_s: torch.Tensor, e_plus: torch.Tensor, e_z: torch.Tensor) -> torch.Tensor:
        return self.value_of_distance(self.distance(e_s, e_plus))[None]


HEADS = {"monolithic": MonolithicHeads, "multilinear": MultilinearHeads}


def make_heads(config: ICVFModelConfig, emb_dim: int) -> nn.Module:
    if config.type == "quasimetric":
        return QuasimetricHeads(emb_dim, config.hidden_dims, config.layer_norm, config.latent_dim,
                                config.dim_per_component, config.discount)
    return HEADS[config.type](config.num_heads, emb_dim, config.hidden_dims, config.layer_norm)


# --- the model --------------------------------------------------------------------------------



# The sizes a saved value's config.json may give (a hostile or damaged file otherwise asks torch for 10^30-element
# tensors, which fails deep in C++): each dimension of an observation, each hidden layer's width.
MAX_DIM = 1 << 16
SIZE_FIELDS = ("obs_shape", "hidden_dims", "channels", "num_heads", "latent_dim", "num_features", "dims", "camera_shapes")


def check_config_numbers(config: dict, where) -> None:
    """Every number in a value's config.json finite, and every size in SIZE_FIELDS an integer in [1, MAX_DIM]."""
    import math

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                yield from walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(x, list):
            for i, v in enumerate(x):
                yield from walk(v, f"{path}[{i}]")
        else:
            yield path, x

    for key, v in walk(config, ""):
        if isinstance(v, float) and not math.isfinite(v):
            raise VivaError(f"{where}: {key} is {v}; a value's settings are finite numbers")
        field = key.split(".")[-1].split("[")[0]
        if field in SIZE_FIELDS and v is not None and not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_DIM):
            raise VivaError(f"{where}: {key} is {str(v)[:40]!r}; a size must be an integer from 1 to {MAX_DIM}")


class ICVFValue(
    nn.Module,
    PyTorchModelHubMixin,
    library_name="viva-lerobot",
    tags=["icvf", "viva", "value-function"],
    paper_url="https://arxiv.org/abs/2304.04782",
):
    """forward(s, s+, z) -> (num_heads, B); value(s, g) -> (B,) for RL (no grad, model's device)."""

    def __init__(self, config: ICVFModelConfig | dict):
        super().__init__()
        if isinstance(config, dict):  # from config.json
            config = model_config_from_dict(config)
        if not config.obs_shape:
            raise ValueError("ICVFModelConfig.obs_shape must be set (the trainer fills it in from the data)")
        if config.obs_key is not None and is_image_key(config.obs_key) != config.encoder.is_image:
            kind = "an image" if is_image_key(config.obs_key) else "a state"
            raise VivaError(
                f"obs_key {config.obs_key!r} is {kind} feature but encoder {config.encoder.type!r} "
                f"is {'an image' if config.encoder.is_image else 'a state'} encoder"
            )
        config = dataclasses.replace(config, hidden_dims=config.resolved_hidden_dims())
        self.config = config
        # The model card's record (icvf/card.py): set by viva-train, read back with the weights.
        self.card_info: dict | None = None
        self._card_dir: Path | None = None  # the folder the card's figures are copied from
        self._hub_mixin_config = model_config_to_dict(config)  # what config.json holds

        self.is_image = config.encoder.is_image
        if not self.is_image:
            self.register_buffer("obs_mean", torch.zeros(config.obs_shape))
            self.register_buffer("obs_std", torch.ones(config.obs_shape))
        transforms = config.camera_transforms()  # per camera (crop, resize), checked
        if config.camera_shapes:  # several cameras side by side: each its own transform and encoder
            if not self.is_image:
                raise VivaError("a value over several cameras needs an image encoder (--model.encoder.type=...)")
            self.transform = ImageTransform(config.obs_shape, None, None)  # (the cameras' own are in the encoder)
            self.encoder = CameraEncoders(config.encoder, config.camera_shapes, transforms)
        else:
            # an image value's crop and resize (config.crop / config.resize), applied before the encoder in `embed`
            self.transform = ImageTransform(config.obs_shape, *transforms[0]) if self.is_image else None
            self.encoder = make_encoder(config.encoder, self.transform.out_shape if self.transform else config.obs_shape)
        self.heads = make_heads(config, self.encoder.out_dim)  # --model.type: monolithic | multilinear | quasimetric

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def set_normalization(self, mean: np.ndarray | torch.Tensor, std: np.ndarray | torch.Tensor) -> None:
        """Store the dataset's per-dimension mean and std of the state (no-op for images)."""
        if self.is_image or not self.config.normalize_obs:
            return
        self.obs_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.obs_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(MIN_OBS_STD))

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """e(obs): one encoder pass for any stack of observations (B, *obs_shape) -> (B, E)."""
        if not self.is_image:
            obs = (obs.float() - self.obs_mean) / self.obs_std
        elif self.transform.active:
            obs = self.transform(obs)
        return self.encoder(obs)

    def forward(self, s: torch.Tensor, s_plus: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """V_k(s, s+, z) for every head: (K, B). The three observations share one encoder pass."""
        e_s, e_plus, e_z = self.embed(torch.cat([s, s_plus, z])).split(s.shape[0])
        return self.heads(e_s, e_plus, e_z)

    @property
    def is_quasimetric(self) -> bool:
        return isinstance(self.heads, QuasimetricHeads)

    def distance(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """A quasimetric value's d(s, g) in value steps, (B,); s and g share one encoder pass."""
        e_s, e_g = self.embed(torch.cat([s, g])).split(s.shape[0])
        return self.heads.distance(e_s, e_g)

    def target_values(self, s: torch.Tensor, s_next: torch.Tensor, s_plus: torch.Tensor, z: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The loss's three target evaluations in one encoder pass and one head pass:
        V(s', s+, z), V(s', z, z), V(s, z, z), each (K, B)."""
        b = s.shape[0]
        e_s, e_next, e_plus, e_z = self.embed(torch.cat([s, s_next, s_plus, z])).split(b)
        v = self.heads(
            torch.cat([e_next, e_next, e_s]), torch.cat([e_plus, e_z, e_z]), torch.cat([e_z, e_z, e_z])
        )
        return v[:, :b], v[:, b:2 * b], v[:, 2 * b:]

    @torch.no_grad()
    def goal_embedding(self, g: torch.Tensor | np.ndarray) -> torch.Tensor:
        """e(g) of ONE goal, (1, E): encode a goal once per run and give it to `value(s, goal_embedding=...)`
        at every step instead of encoding the goal again with every state."""
        g = self._as_obs(g)
        if g.shape[0] != 1:
            raise ValueError(f"goal_embedding(g): one goal expected, got a batch of {g.shape[0]}")
        return self.embed(g)

    @torch.no_grad()
    def value(self, s: torch.Tensor | np.ndarray, g: torch.Tensor | np.ndarray | None = None,
              batch_size: int | None = None, goal_embedding: torch.Tensor | None = None) -> torch.Tensor:
        """V(s, g) = mean_k V_k(s, g, g), (B,), on the model's device; `batch_size` chunks big inputs.
        One goal for every state (g of one row, or its `goal_embedding`) is encoded once, not per state."""
        s = self._as_obs(s)
        if goal_embedding is None:
            if g is None:
                raise ValueError("value(s, g): give the goal g or its goal_embedding")
            g = self._as_obs(g)
            if g.shape[0] == 1 and s.shape[0] > 1:
                goal_embedding = self.embed(g)
            elif s.shape != g.shape:
                raise ValueError(f"value(s, g): s has shape {tuple(s.shape)} but g has {tuple(g.shape)}")
        chunk = batch_size or s.shape[0]
        out = []
        for start in range(0, s.shape[0], chunk):
            s_c = s[start:start + chunk]
            if goal_embedding is not None:
                e_s = self.embed(s_c)
                e_g = goal_embedding.expand(e_s.shape[0], -1)
            else:  # a goal per state: both in one encoder pass
                e_s, e_g = self.embed(torch.cat([s_c, g[start:start + chunk]])).split(s_c.shape[0])
            out.append(self.heads(e_s, e_g, e_g).mean(0))
        return torch.cat(out)

    def _as_obs(self, x: torch.Tensor | np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(x, device=self.device)
        if not self.is_image:
            x = x.float()
        if x.dim() == len(self.config.obs_shape):  # a single observation
            x = x.unsqueeze(0)
        return x

    def reset_heads(self) -> None:
        """Re-initialise the value heads (keep the encoder): fine-tuning with --value.path + --reset_heads."""
        for module in self.heads.modules():
            if isinstance(module, (EnsembleLinear, EnsembleLayerNorm)):
                module.reset_parameters()
        if self.is_quasimetric:
            with torch.no_grad():
                self.heads.raw_alpha.zero_()
                self.heads.log_lambda.zero_()

    # --- the model card (README.md): icvf/card.py -------------------------------------------------
    def generate_model_card(self, *args, **kwargs):
        """The value's card, written by save_pretrained and push_to_hub (huggingface_hub calls this)."""
        from huggingface_hub import ModelCard

        from viva_lerobot.icvf.card import model_card_text

        return ModelCard(model_card_text(self.card_info or {}, self._hub_mixin_config, kwargs.get("repo_id")))

    def _save_pretrained(self, save_directory: Path) -> None:
        super()._save_pretrained(save_directory)  # model.safetensors
        # The weights' sha256, checked on every local load (as a training checkpoint's are on resume):
        # a flipped byte inside a tensor still parses, and would load as a silently different value.
        weights = Path(save_directory) / WEIGHTS_FILE
        (Path(save_directory) / CHECKSUMS_FILE).write_text(json.dumps({WEIGHTS_FILE: sha256_of(weights)}, indent=2))
        if self.card_info is not None:
            from viva_lerobot.icvf.card import CARD_INFO_FILE, copy_figures

            copy_figures(self.card_info, self._card_dir, Path(save_directory))
            (Path(save_directory) / CARD_INFO_FILE).write_text(json.dumps(self.card_info, indent=2, default=str))

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path, **kwargs) -> ICVFValue:
        """Load from a folder written by save_pretrained or a hub repo id (weights must match exactly)."""
        kwargs.setdefault("strict", True)
        path = Path(pretrained_model_name_or_path)
        if path.is_dir():
            if not (path / "model.safetensors").exists():
                raise VivaError(f"{path} is not a saved ICVF value (no model.safetensors; a training run "
                                "writes it to <output_dir>/final/)")
            if not (path / "config.json").exists():
                raise VivaError(f"{path} has weights but no config.json, so it is not a saved value (a training "
                                "checkpoint keeps model_config.json: load <output_dir>/final/ instead)")
            try:
                config = json.loads((path / "config.json").read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise VivaError(f"{path / 'config.json'}: damaged ({e}); the value cannot be loaded") from e
            if not isinstance(config, dict):
                raise VivaError(f"{path / 'config.json'}: a JSON {type(config).__name__}, not the object of a value's "
                                "settings; the value cannot be loaded")
            check_config_numbers(config, path / "config.json")
            return super().from_pretrained(path, **kwargs)
        try:
            return super().from_pretrained(pretrained_model_name_or_path, **kwargs)
        except Exception as e:  # neither a local folder nor a reachable hub repo
            raise VivaError(f"cannot load an ICVF value from {str(pretrained_model_name_or_path)!r}: there is no "
                            f"such local folder and the hub lookup failed ({type(e).__name__}: {e})") from e

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, **kwargs):
        # A local folder: load it here (the mixin's version prints a line on every load).
        if Path(model_id).is_dir():
            from safetensors.torch import load_model

            hub_args = ("revision", "cache_dir", "force_download", "local_files_only", "token")
            try:
                model = cls(**{k: v for k, v in kwargs.items() if k not in hub_args})
            except Exception as e:  # a config.json that decodes but describes no valid model
                raise VivaError(f"{Path(model_id) / 'config.json'}: not a valid value config "
                                f"({type(e).__name__}: {' '.join(str(e).split())[:200]})") from e
            weights = Path(model_id) / WEIGHTS_FILE
            check_weights_checksum(Path(model_id))
            try:
                load_model(model, str(weights), strict=strict, device=map_location)
            except Exception as e:  # SafetensorError (damaged bytes), RuntimeError (shapes or keys that differ)
                raise VivaError(f"{weights}: cannot load the weights ({type(e).__name__}: "
                                f"{' '.join(str(e).split())[:300]}); the file is damaged or belongs to another "
                                "model") from e
            # NaN or inf weights load without complaint and give NaN values (a rank correlation of 0.0,
            # NaN rewards): the training never writes them, so such a file is damaged.
            bad = [name for name, t in model.state_dict().items() if t.is_floating_point() and not torch.isfinite(t).all()]
            if bad:
                raise VivaError(f"{weights}: the weights hold NaN or inf ({', '.join(bad[:3])}"
                                f"{' and more' if len(bad) > 3 else ''}); the file is damaged")
            from viva_lerobot.icvf.card import read_card_info

            model.card_info, model._card_dir = read_card_info(Path(model_id)), Path(model_id)
            return model
        model = super()._from_pretrained(model_id=model_id, map_location=map_location, strict=strict, **kwargs)
        try:  # the card's record, when the repo has one
            from huggingface_hub import hf_hub_download

            from viva_lerobot.icvf.card import CARD_INFO_FILE

            card = hf_hub_download(model_id, CARD_INFO_FILE, revision=kwargs.get("revision"),
                                   cache_dir=kwargs.get("cache_dir"), token=kwargs.get("token"))
            model.card_info = json.loads(Path(card).read_text())
        except Exception:  # an older repo without it: the weights are what matters
            model.card_info = None
        return model

    def push_to_hub(self, repo_id: str, **kwargs) -> str:
        """The mixin's upload of a save_pretrained folder: weights, config.json, the model card
        (README.md), value_card.json and the card's figures."""
        kwargs.setdefault("model_card_kwargs", {"repo_id": repo_id})
        try:
            return super().push_to_hub(repo_id, **kwargs)
        except Exception as e:  # network, authentication or offline mode: say what to do instead
            raise VivaError(
                f"push_to_hub({repo_id!r}) failed: {type(e).__name__}: {str(e).rstrip('.')}. Pushing needs network access "
                "to huggingface.co and a token (`hf auth login` or HF_TOKEN); offline, keep the folder "
                "written by save_pretrained(dir) and push it later."
            ) from e
