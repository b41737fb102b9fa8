"""The quasimetric value (--model.type=quasimetric: QRL's IQE head and loss): the quasimetric properties, the IQE
against an interval union computed by hand, the loss against a hand computation, learning on a chain, and the
consumers reading it as they read an ICVF value."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr
from test_icvf_trainer import CHAIN_LEN, chain_config, chain_index

from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.config import ICVFConfig, QRLConfig, QuasimetricConfig
from viva_lerobot.icvf.loss import qrl_loss
from viva_lerobot.icvf.model import ICVFValue, iqe
from viva_lerobot.icvf.trainer import train


def _model(dim: int = 5, seed: int = 0, **kw) -> ICVFValue:
    torch.manual_seed(seed)
    cfg = QuasimetricConfig(hidden_dims=[32, 32], latent_dim=16, dim_per_component=4, obs_shape=[dim],
                            obs_key="observation.state", **kw)
    model = ICVFValue(cfg).eval()
    with torch.no_grad():
        model.heads.raw_alpha.fill_(0.3)  # a mixture of mean and max, not the 0.5 of initialisation
    return model


def _union_length(intervals: list[tuple[float, float]]) -> float:
    """Merge the intervals (a, b), a < b, and add up the merged lengths: the textbook way."""
    total, cur = 0.0, None
    for a, b in sorted(intervals):
        if cur is None or a > cur[1]:
            if cur is not None:
                total += cur[1] - cur[0]
            cur = [a, b]
        else:
            cur[1] = max(cur[1], b)
    return total + (cur[1] - cur[0] if cur else 0.0)


def test_iqe_equals_the_union_of_intervals_by_hand():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(50, 12)), rng.normal(size=(50, 12))
    y[:5] = x[:5]  # some equal rows, some intervals of zero length
    got = iqe(torch.tensor(x), torch.tensor(y), 4).numpy()
    for r in range(50):
        for c in range(3):
            xs, ys = x[r, 4 * c:4 * c + 4], y[r, 4 * c:4 * c + 4]
            want = _union_length([(a, b) for a, b in zip(xs, ys) if a < b])
            assert got[r, c] == pytest.approx(want, abs=1e-12)


def test_the_value_is_a_quasimetric():
    model = _model()
    s, m, g = (torch.randn(400, 5, generator=torch.Generator().manual_seed(k)) for k in (1, 2, 3))
    with torch.no_grad():
        d = lambda a, b: model.distance(a, b)  # noqa: E731
        assert torch.equal(d(s, s), torch.zeros(400))  # d(s, s) = 0 exactly
        assert (d(s, g) >= 0).all()
        assert (d(s, g) <= d(s, m) + d(m, g) + 1e-5).all()  # the triangle inequality on every random triple
        assert (d(s, g) - d(g, s)).abs().max() > 1e-3  # asymmetry is possible (and present at random weights)
        # V(s, g) = V(s, g, g) in the ICVF's units: -(1 - gamma^d) / (1 - gamma), 0 at the goal
        v = model.value(s, g)
        torch.testing.assert_close(v, -(1 - 0.99 ** d(s, g)) / (1 - 0.99))
        assert torch.equal(model.value(s, s), torch.zeros(400))


def test_qrl_loss_equals_a_hand_computation():
    model = _model(seed=4).train()
    with torch.no_grad():
        model.heads.log_lambda.fill_(math.log(2.5))
    g = torch.Generator().manual_seed(7)
    batch = {"obs": torch.randn(32, 5, generator=g), "outcome": torch.randn(32, 5, generator=g)}
    batch["next_obs"] = batch["obs"] + 0.3 * torch.randn(32, 5, generator=g)
    loss, metrics = qrl_loss(model, batch, eps=0.05)
    # by hand, in float64: the latents from the model's own MLP, then the union lengths and the formula
    with torch.no_grad():
        lat = [model.heads.latent(model.embed(batch[k])).double().numpy() for k in ("obs", "next_obs", "outcome")]
    alpha = 1 / (1 + math.exp(-0.3))

    def dist(a, b):
        comps = [_union_length([(p, q) for p, q in zip(a[4 * c:4 * c + 4], b[4 * c:4 * c + 4]) if p < q])
                 for c in range(4)]
        return alpha * np.mean(comps) + (1 - alpha) * np.max(comps)

    d_pos = np.array([dist(a, b) for a, b in zip(lat[0], lat[1])])
    d_neg = np.array([dist(a, b) for a, b in zip(lat[0], lat[2])])
    softplus = lambda x: np.log1p(np.exp(-np.abs(x))) + np.maximum(x, 0)  # noqa: E731
    neg = np.mean(100 * softplus(5 - d_neg / 100))
    pos = np.mean(np.maximum(d_pos - 1, 0) ** 2)
    assert pos > 0  # the constraint term is exercised
    want = neg + 2.5 * pos + 2.5 * (0.05 - pos)
    assert float(loss) == pytest.approx(want, rel=1e-5)
    assert float(metrics["d_pos_loss"]) == pytest.approx(pos, rel=1e-5)
    # the gradients: lambda's is (eps - pos) * lambda (its dual ascent); the distance terms do not move lambda
    loss.backward()
    assert float(model.heads.log_lambda.grad) == pytest.approx(2.5 * (0.05 - pos), rel=1e-4)


def test_a_quasimetric_value_learns_the_chain_and_loads_like_an_icvf_value(tmp_path):
    from viva_lerobot.rl.frozen_value import FrozenValue

    out = tmp_path / "run"
    cfg = chain_config(out, model=QuasimetricConfig(hidden_dims=[64, 64], latent_dim=32, dim_per_component=8),
                       icvf=ICVFConfig(discount=0.95, p_trajgoal=0.0, p_randomgoal=1.0, p_currgoal=0.0),
                       qrl=QRLConfig(eps=0.05), steps=800)
    metrics = train(cfg, chain_index())
    model = ICVFValue.from_pretrained(out / "final")
    assert model.is_quasimetric and model.config.discount == 0.95  # the trainer gave it --icvf.discount
    eye = torch.eye(CHAIN_LEN)
    values, distances, steps = [], [], []
    for goal in range(2, CHAIN_LEN):
        values.append(model.value(eye[: goal + 1], eye[goal]).numpy())
        distances.append(goal - np.arange(goal + 1))
    rho = spearmanr(np.concatenate(values), -np.concatenate(distances)).statistic
    assert rho > 0.9, f"Spearman(V, -distance) = {rho:.3f}"
    with torch.no_grad():
        one_step = model.distance(eye[:-1], eye[1:])  # d(s, s') near 1 (the constraint), far pairs further
        far = model.distance(eye[:1], eye[-1:])
    assert one_step.mean() < 2.5 and far > 5 * one_step.mean(), (one_step, far)  # 1.8 and 18.4 seen at 800 steps
    assert metrics["model_type"] == "quasimetric"
    # what viva-rl, the reward model and viva-progress read: the frozen value, V <= 0 and 0 at the goal
    frozen = FrozenValue(out / "final", "cpu")
    v = frozen.values(eye.numpy(), eye[-1].numpy())
    assert v[-1] == pytest.approx(0.0, abs=1e-6) and (v <= 1e-6).all() and v[0] < v[-2]


def test_quasimetric_settings_are_checked():
    with pytest.raises(VivaError, match="one head"):
        QuasimetricConfig(num_heads=2)
    with pytest.raises(VivaError, match="multiple of model.dim_per_component"):
        QuasimetricConfig(latent_dim=30, dim_per_component=8)
    with pytest.raises(VivaError, match="qrl.eps must be positive"):
        QRLConfig(eps=0.0)
