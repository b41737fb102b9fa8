"""ICVFValue: batched heads, encoders, value(s, g), hub-format round trip, configs and recipes."""

from __future__ import annotations

from pathlib import Path

import draccus
import huggingface_hub.constants
import numpy as np
import pytest
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.features import OBS_IMAGE, OBS_STATE
from viva_lerobot.icvf.config import (
    D4PGEncoderConfig,
    FourierEncoderConfig,
    ImpalaEncoderConfig,
    MLPEncoderConfig,
    MonolithicConfig,
    MultilinearConfig,
    ResNetV2EncoderConfig,
    TrainConfig,
)
from viva_lerobot.icvf.encoders import StdConv2d, to_float_image
from viva_lerobot.icvf.model import ICVFValue

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def _state_model(cls=MonolithicConfig, heads: int = 2, seed: int = 0, **kw) -> ICVFValue:
    torch.manual_seed(seed)
    model = ICVFValue(cls(obs_key=OBS_STATE, obs_shape=[6], hidden_dims=[16, 8], num_heads=heads, **kw))
    with torch.no_grad():  # non-trivial LayerNorm parameters and normalisation
        for name, p in model.named_parameters():
            if "norms" in name:
                p.add_(0.3 * torch.randn_like(p))
        model.set_normalization(torch.randn(6), torch.rand(6) + 0.5)
    return model


def _obs(b: int = 9, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(b, 6, generator=g) for _ in range(3))


@pytest.mark.parametrize("cls", [MonolithicConfig, MultilinearConfig])
def test_batched_heads_equal_each_head_run_alone(cls):
    heads = 3
    model = _state_model(cls, heads=heads)
    s, s_plus, z = _obs()
    batched = model(s, s_plus, z)
    assert batched.shape == (heads, 9)
    for k in range(heads):
        single = _state_model(cls, heads=1)
        # Copy head k's slice of every stacked parameter into the one-head model.
        state = {name: (t[k:k + 1] if name.startswith("heads.") else t) for name, t in model.state_dict().items()}
        single.load_state_dict(state)
        torch.testing.assert_close(single(s, s_plus, z)[0], batched[k], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(batched[0], batched[1])  # heads are independently initialised


@pytest.mark.parametrize("cls", [MonolithicConfig, MultilinearConfig])
def test_value_is_the_head_mean_of_v_s_g_g(cls):
    model = _state_model(cls)
    s, g, _ = _obs()
    v = model.value(s, g)
    assert v.shape == (9,) and not v.requires_grad and v.device == model.device
    torch.testing.assert_close(v, model(s, g, g).mean(0).detach())
    # One goal for many states, numpy inputs, and chunking give the same numbers.
    one_goal = model.value(s.numpy(), g[0].numpy(), batch_size=4)
    torch.testing.assert_close(one_goal, model(s, g[:1].expand(9, 6), g[:1].expand(9, 6)).mean(0).detach())


def test_target_values_match_three_separate_forwards():
    model = _state_model(MultilinearConfig)
    s, s_plus, z = _obs()
    s_next = torch.randn(9, 6)
    v_next_plus, v_next_zz, v_zz = model.target_values(s, s_next, s_plus, z)
    torch.testing.assert_close(v_next_plus, model(s_next, s_plus, z))
    torch.testing.assert_close(v_next_zz, model(s_next, z, z))
    torch.testing.assert_close(v_zz, model(s, z, z))


@pytest.mark.parametrize("cls", [MonolithicConfig, MultilinearConfig])
def test_save_pretrained_from_pretrained_round_trip(tmp_path, cls):
    model = _state_model(cls, encoder=MLPEncoderConfig(hidden_dims=[12]))
    model.save_pretrained(tmp_path)
    assert (tmp_path / "config.json").exists() and (tmp_path / "model.safetensors").exists()
    loaded = ICVFValue.from_pretrained(tmp_path)
    assert type(loaded.config) is cls and loaded.config == model.config
    assert loaded.config.encoder == MLPEncoderConfig(hidden_dims=[12])
    torch.testing.assert_close(loaded.obs_mean, model.obs_mean)  # normalisation travels with the model
    s, s_plus, z = _obs()
    torch.testing.assert_close(loaded(s, s_plus, z), model(s, s_plus, z), rtol=0, atol=0)


def test_fourier_encoder_features_phases_and_round_trip(tmp_path):
    from viva_lerobot.icvf.encoders import FourierEncoder

    enc = FourierEncoder(FourierEncoderConfig(num_features=5, scale=2.0, dims=2, seed=3), [6])
    x = torch.randn(4, 6)
    out = enc(x)
    assert out.shape == (4, 6 + 10) and enc.out_dim == 16
    phase = 2 * np.pi * x[:, :2].numpy().astype(np.float64) @ enc.freqs.numpy().astype(np.float64)
    np.testing.assert_allclose(out[:, :6].numpy(), x.numpy())  # the state itself comes first
    np.testing.assert_allclose(out[:, 6:11].numpy(), np.sin(phase), atol=1e-5)
    np.testing.assert_allclose(out[:, 11:].numpy(), np.cos(phase), atol=1e-5)
    # only the first `dims` dimensions are projected: moving a velocity leaves the features alone
    y = x.clone()
    y[:, 3] += 1.0
    torch.testing.assert_close(enc(y)[:, 6:], out[:, 6:])
    # phases are computed in float32 under bf16 autocast (bf16 would be off by ~0.5 rad at 100 rad)
    big = torch.full((1, 6), 8.0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        f_auto = enc(big)
    torch.testing.assert_close(f_auto[:, 6:].float(), enc(big)[:, 6:], atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="dims 7"):
        FourierEncoder(FourierEncoderConfig(dims=7), [6])
    # the frequencies travel with the saved model
    model = _state_model(encoder=FourierEncoderConfig(num_features=4, seed=1))
    model.save_pretrained(tmp_path)
    loaded = ICVFValue.from_pretrained(tmp_path)
    torch.testing.assert_close(loaded.encoder.freqs, model.encoder.freqs, rtol=0, atol=0)
    s, s_plus, z = _obs()
    torch.testing.assert_close(loaded(s, s_plus, z), model(s, s_plus, z), rtol=0, atol=0)


def test_from_pretrained_names_a_missing_or_wrong_folder(tmp_path, monkeypatch):
    with pytest.raises(VivaError, match="no model.safetensors"):
        ICVFValue.from_pretrained(tmp_path)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(VivaError, match="no such local folder"):
        ICVFValue.from_pretrained(str(tmp_path / "missing" / "final"))
    # a training checkpoint: weights without config.json
    _state_model().save_pretrained(tmp_path / "ckpt")
    (tmp_path / "ckpt" / "config.json").rename(tmp_path / "ckpt" / "model_config.json")
    with pytest.raises(VivaError, match="ckpt has weights but no config.json"):
        ICVFValue.from_pretrained(tmp_path / "ckpt")


def test_image_model_round_trip_and_uint8_layouts(tmp_path):
    torch.manual_seed(0)
    model = ICVFValue(MonolithicConfig(encoder=D4PGEncoderConfig(), obs_key=OBS_IMAGE, obs_shape=[32, 32, 3]))
    assert model.config.hidden_dims == [256, 256]  # the method's image heads
    x = torch.randint(0, 256, (4, 32, 32, 3), dtype=torch.uint8)
    hwc = model(x, x.flip(0), x)
    chw = model(*(t.permute(0, 3, 1, 2) for t in (x, x.flip(0), x)))
    torch.testing.assert_close(hwc, chw)
    model.save_pretrained(tmp_path)
    torch.testing.assert_close(ICVFValue.from_pretrained(tmp_path)(x, x.flip(0), x), hwc, rtol=0, atol=0)


def test_state_model_defaults_to_the_maze_heads():
    model = ICVFValue(MonolithicConfig(obs_key=OBS_STATE, obs_shape=[29]))
    assert model.config.hidden_dims == [512, 512, 512] and model.config.num_heads == 2
    assert len(model.heads.mlp.norms) == 3  # LayerNorm on every hidden layer


def test_images_are_scaled_once_and_must_be_uint8():
    x = torch.full((1, 4, 4, 3), 255, dtype=torch.uint8)
    assert to_float_image(x).shape == (1, 3, 4, 4) and to_float_image(x).max().item() == 1.0
    with pytest.raises(TypeError, match="uint8"):
        to_float_image(x.float() / 255)


@pytest.mark.parametrize(
    "encoder, shape, out_dim",
    [
        (ImpalaEncoderConfig(), [64, 64, 3], 32 * 8 * 8),  # 3 stride-2 pools: 64 -> 8
        (D4PGEncoderConfig(), [64, 64, 3], 50),
        (ResNetV2EncoderConfig(width=32), [32, 32, 3], 32 * 4 * 8),  # global average pool of the last stage
    ],
)
def test_image_encoders(encoder, shape, out_dim):
    torch.manual_seed(0)
    model = ICVFValue(MonolithicConfig(encoder=encoder, obs_key=OBS_IMAGE, obs_shape=shape))
    assert model.encoder.out_dim == out_dim
    x = torch.randint(0, 256, (2, *shape), dtype=torch.uint8)
    e = model.embed(x)
    assert e.shape == (2, out_dim) and torch.isfinite(e).all()
    if isinstance(encoder, D4PGEncoderConfig):
        assert e.abs().max() <= 1.0  # tanh output
    if isinstance(encoder, ResNetV2EncoderConfig):
        convs = [m for m in model.encoder.modules() if isinstance(m, StdConv2d)]
        assert len(convs) == 1 + 3 * 8 + 4  # stem, 8 bottlenecks of 3 convs, 4 projections
        norms = [m for m in model.encoder.modules() if isinstance(m, torch.nn.GroupNorm)]
        assert norms and all(m.num_groups == 32 for m in norms)


def test_state_encoder_on_an_image_key_is_refused():
    with pytest.raises(VivaError, match="image"):
        ICVFValue(MonolithicConfig(obs_key=OBS_IMAGE, obs_shape=[8, 8, 3]))


def test_push_to_hub_offline_fails_with_a_clear_message(monkeypatch):
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(VivaError, match=r"push_to_hub\('someone/icvf'\) failed: .*offline.*save_pretrained"):
        _state_model().push_to_hub("someone/icvf")


def test_config_type_flags_select_variants():
    cfg = draccus.parse(TrainConfig, args=["--model.type=multilinear", "--model.encoder.type=impala",
                                           "--dataset.root=[a,b]", "--dataset.weights=[0.7,0.3]",
                                           "--output_dir=x"])
    assert isinstance(cfg.model, MultilinearConfig) and isinstance(cfg.model.encoder, ImpalaEncoderConfig)
    assert cfg.dataset.root == ["a", "b"] and cfg.dataset.weights == [0.7, 0.3]
    default = draccus.parse(TrainConfig, args=["--dataset.root=a", "--output_dir=x"])
    assert isinstance(default.model, MonolithicConfig) and default.dataset.root == "a"


@pytest.mark.parametrize("name", ["icvf_pointmaze_corrupt", "icvf_antmaze", "icvf_ego4d", "icvf_video_cpu"])
def test_recipes_load(name):
    cfg = draccus.parse(TrainConfig, config_path=RECIPES / f"{name}.yaml", args=["--output_dir=x"])
    if name == "icvf_pointmaze_corrupt":  # its documented departures: no random goals, 6-frame steps
        assert (cfg.icvf.p_trajgoal, cfg.icvf.p_randomgoal, cfg.icvf.p_currgoal) == (0.9, 0.0, 0.1)
        assert cfg.icvf.frame_stride == 6
    else:  # the method's goal mixture
        assert cfg.icvf.p_trajgoal == 0.8 and cfg.icvf.p_randomgoal == 0.1 and cfg.icvf.p_currgoal == 0.1
        assert cfg.icvf.frame_stride == 1
    assert cfg.icvf.intent_sametraj and cfg.icvf.p_samegoal == 0.5 and cfg.icvf.expectile == 0.9
    assert isinstance(cfg.model, MonolithicConfig)
    if name == "icvf_ego4d":  # the method's Ego4D table
        assert isinstance(cfg.model.encoder, ResNetV2EncoderConfig) and cfg.model.hidden_dims == [256, 256]
        assert (cfg.optimizer.batch_size, cfg.optimizer.lr, cfg.optimizer.eps) == (64, 6e-5, 1.5e-4)
        assert cfg.icvf.discount == 0.98
    if name in ("icvf_pointmaze_corrupt", "icvf_antmaze"):
        assert cfg.model.hidden_dims == [512, 512, 512] and cfg.optimizer.batch_size == 256
    if name == "icvf_antmaze":
        assert cfg.icvf.discount == 0.999


def test_value_output_is_finite_for_extreme_normalisation():
    model = _state_model()
    model.set_normalization(np.zeros(6), np.zeros(6))  # constant features: std is floored, not 0
    assert torch.isfinite(model.value(*_obs()[:2])).all()
