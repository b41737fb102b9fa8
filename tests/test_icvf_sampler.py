"""The ICVF sampler: goal mixture, success rates, rewards, masks, s' and dataset weights.

Expected frequencies are computed exactly from the episode structure; tolerances are 5 binomial
standard deviations of the sample size, so a wrong mixture (a few percent off) fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.config import ICVFConfig
from viva_lerobot.icvf.sampler import ICVFSampler

N_SAMPLES = 400_000


def _dones(lengths) -> np.ndarray:
    dones = np.zeros(int(np.sum(lengths)), dtype=bool)
    dones[np.cumsum(lengths) - 1] = True
    return dones


@pytest.fixture(scope="module")
def episodes():
    lengths = np.random.default_rng(0).integers(1, 40, size=60)  # includes 1-frame episodes
    dones = _dones(lengths)
    end = np.flatnonzero(dones)[np.searchsorted(np.flatnonzero(dones), np.arange(len(dones)))]
    return dones, end


def _close(observed: float, expected: float, n: int = N_SAMPLES):
    sigma = np.sqrt(max(expected * (1 - expected), 1e-12) / n)
    assert abs(observed - expected) < 5 * sigma + 1e-9, f"observed {observed:.5f}, expected {expected:.5f}"


def _goal_probs(i, end, n, p_traj, p_rand, p_curr):
    """Per row: P(goal == i), P(goal in (i, end]), P(goal outside [i, end])."""
    length = end[i] - i + 1
    at_i = p_curr + p_traj / length + p_rand / n
    ahead = p_traj * (length - 1) / length + p_rand * (length - 1) / n
    return at_i, ahead, 1.0 - at_i - ahead


def _categories(goal, i, end):
    return (goal == i), (goal > i) & (goal <= end[i]), (goal < i) | (goal > end[i])


@pytest.mark.parametrize("mix", [(0.5, 0.3, 0.2), (0.8, 0.1, 0.1)])
def test_goal_mixture_matches_configured_probabilities(episodes, mix):
    dones, end = episodes
    n = len(dones)
    sampler = ICVFSampler(dones, ICVFConfig())
    rng = np.random.default_rng(1)
    i = rng.integers(0, n - 1, size=N_SAMPLES)
    goal = sampler.sample_goals(i, rng, *mix)
    for observed, expected in zip(_categories(goal, i, end), _goal_probs(i, end, n, *mix)):
        _close(observed.mean(), expected.mean())
    assert goal.min() >= 0 and goal.max() <= n - 1


def test_trajectory_goals_are_uniform_on_i_to_end(episodes):
    dones, end = episodes
    sampler = ICVFSampler(dones, ICVFConfig())
    rng = np.random.default_rng(2)
    start = int(np.argmax(end - np.arange(len(dones))))  # the row with the longest way to its episode end
    length = end[start] - start + 1
    assert length >= 20
    goal = sampler.sample_goals(np.full(N_SAMPLES, start), rng, 1.0, 0.0, 0.0)
    counts = np.bincount(goal - start, minlength=length)
    assert len(counts) == length  # never past the episode's last frame
    for c in counts:  # each offset 0 .. length-1 equally likely
        _close(c / N_SAMPLES, 1.0 / length)


def test_success_rates_rewards_and_masks(episodes):
    dones, end = episodes
    n = len(dones)
    cfg = ICVFConfig(p_trajgoal=0.5, p_randomgoal=0.3, p_currgoal=0.2, p_samegoal=0.5, reward_scale=2.0,
                     reward_shift=-1.0)
    batch = ICVFSampler(dones, cfg).sample(N_SAMPLES, np.random.default_rng(3))

    # Exact expectations with i uniform over [0, n - 2].
    rows = np.arange(n - 1)
    at_i = _goal_probs(rows, end, n, 0.5, 0.3, 0.2)[0]
    _close((batch.intent == batch.obs).mean(), at_i.mean())
    _close((batch.outcome == batch.obs).mean(), at_i.mean())  # s+ = z or an independent draw: same marginal
    # P(s+ == z) = p_same + (1 - p_same) * P(two independent goals coincide).
    length = end[rows] - rows + 1
    coincide = at_i**2 + (length - 1) * (0.5 / length + 0.3 / n) ** 2 + (n - length) * (0.3 / n) ** 2
    _close((batch.outcome == batch.intent).mean(), (0.5 + 0.5 * coincide).mean())

    # Success is index equality on the current state; r = success * scale + shift; m = 1 - success.
    for goal, reward, mask in ((batch.outcome, batch.reward_outcome, batch.mask_outcome),
                               (batch.intent, batch.reward_intent, batch.mask_intent)):
        success = goal == batch.obs
        np.testing.assert_array_equal(reward, np.where(success, 1.0, -1.0).astype(np.float32))
        np.testing.assert_array_equal(mask, np.where(success, 0.0, 1.0).astype(np.float32))
        assert reward.dtype == np.float32 and mask.dtype == np.float32


def test_intent_sametraj_gives_random_share_to_trajectory_goals(episodes):
    dones, end = episodes
    n = len(dones)
    cfg = ICVFConfig(p_trajgoal=0.8, p_randomgoal=0.1, p_currgoal=0.1, intent_sametraj=True, p_samegoal=0.0)
    batch = ICVFSampler(dones, cfg).sample(N_SAMPLES, np.random.default_rng(4))
    at_i, _, outside = _categories(batch.intent, batch.obs, end)
    assert not outside.any()  # the intent is never a random goal
    exp_at_i = _goal_probs(batch.obs, end, n, 0.9, 0.0, 0.1)[0]
    _close(at_i.mean(), exp_at_i.mean())
    # The outcome still uses the full mixture (p_samegoal = 0: always an independent draw).
    _, _, exp_outside = _goal_probs(batch.obs, end, n, 0.8, 0.1, 0.1)
    _close(_categories(batch.outcome, batch.obs, end)[2].mean(), exp_outside.mean())


def test_p_samegoal_one_makes_outcome_the_intent(episodes):
    dones, _ = episodes
    batch = ICVFSampler(dones, ICVFConfig(p_samegoal=1.0)).sample(10_000, np.random.default_rng(5))
    np.testing.assert_array_equal(batch.outcome, batch.intent)


def test_current_index_and_next_index(episodes):
    dones, _ = episodes
    n = len(dones)
    batch = ICVFSampler(dones, ICVFConfig()).sample(N_SAMPLES, np.random.default_rng(6))
    assert batch.obs.min() == 0 and batch.obs.max() == n - 2  # uniform over all but the final index
    _close((batch.obs == 0).mean(), 1.0 / (n - 1))
    inside = ~dones[batch.obs]
    np.testing.assert_array_equal(batch.next_obs[inside], batch.obs[inside] + 1)
    np.testing.assert_array_equal(batch.next_obs[~inside], batch.obs[~inside])  # episode end: s' = s
    assert (~inside).any()


def test_frame_stride_steps_k_frames_and_keeps_trajectory_goals_reachable(episodes):
    dones, end = episodes
    k = 3
    sampler = ICVFSampler(dones, ICVFConfig(frame_stride=k, p_trajgoal=1.0, p_randomgoal=0.0, p_currgoal=0.0))
    batch = sampler.sample(N_SAMPLES, np.random.default_rng(8))
    i = batch.obs
    np.testing.assert_array_equal(batch.next_obs, np.minimum(i + k, end[i]))
    # Trajectory goals lie on the k-frame lattice from i, inside the episode, uniformly.
    offset = batch.intent - i
    assert (offset % k == 0).all() and (batch.intent <= end[i]).all() and (offset >= 0).all()
    slots = (end[i] - i) // k + 1
    _close((offset == 0).mean(), (1.0 / slots).mean())
    far = slots >= 3  # the last lattice slot is as likely as the first
    _close((offset[far] == k * (slots[far] - 1)).mean(), (1.0 / slots[far]).mean(), far.sum())
    # Success is on the current state only: the goal i itself.
    np.testing.assert_array_equal(batch.reward_intent == 0.0, batch.intent == i)
    with pytest.raises(VivaError, match="frame_stride"):
        ICVFSampler(dones, ICVFConfig(frame_stride=0))


def test_dataset_weights_mix_datasets():
    dones = np.concatenate([_dones([10] * 100), _dones([30] * 100)])  # 1000 + 3000 frames
    segments = np.repeat([0, 1], [1000, 3000])
    cfg = ICVFConfig(p_trajgoal=0.0, p_randomgoal=1.0, p_currgoal=0.0, p_samegoal=0.0)
    sampler = ICVFSampler(dones, cfg, segments=segments, weights=[3.0, 1.0])
    batch = sampler.sample(N_SAMPLES, np.random.default_rng(7))
    _close((batch.obs < 1000).mean(), 0.75)  # by weight, although dataset 0 has a quarter of the frames
    _close((batch.intent < 1000).mean(), 0.75)  # random goals follow the mixture too
    assert batch.obs.max() == 3998  # the very last frame is never the current state
    _close((batch.obs == 1000).mean(), 0.25 / 2999)  # uniform inside dataset 1 (minus its last frame)
    # Without weights every frame is equally likely.
    plain = ICVFSampler(dones, cfg, segments=segments).sample(N_SAMPLES, np.random.default_rng(8))
    _close((plain.obs < 1000).mean(), 1000 / 3999)


def test_invalid_inputs_are_refused():
    with pytest.raises(VivaError, match="last frame"):
        ICVFSampler(np.array([False, True, False]), ICVFConfig())
    with pytest.raises(VivaError, match="weights"):
        ICVFSampler(_dones([3, 3]), ICVFConfig(), segments=np.array([0, 0, 0, 1, 1, 1]), weights=[1.0])
    with pytest.raises(VivaError, match="sum to 1"):
        ICVFConfig(p_trajgoal=0.5, p_randomgoal=0.5, p_currgoal=0.5)


@pytest.mark.parametrize("stride", [1, 3])
def test_geometric_trajectory_goals_follow_the_hand_computed_distribution(stride):
    """traj_goal=geometric (OGBench's value_geom_sample): the offset in value steps is Geometric(1 - discount) on
    1, 2, ..., clipped at the episode's end, so P(m) = (1 - p)^(m - 1) p below the clip and the rest of the mass,
    (1 - p)^(M - 1), sits on the clip M = (end - i) // stride. Every offset's frequency against that, 5 sigma."""
    discount, length = 0.9, 61
    dones = _dones([length])
    sampler = ICVFSampler(dones, ICVFConfig(discount=discount, traj_goal="geometric", frame_stride=stride))
    rng = np.random.default_rng(2)
    for start in (0, 40):  # far from the end (the clip rarely bites) and near it (it takes much of the mass)
        i = np.full(N_SAMPLES, start)
        goal = sampler.sample_goals(i, rng, 1.0, 0.0, 0.0)
        offsets, rem = np.divmod(goal - start, stride)
        assert (rem == 0).all() and (offsets >= 0).all()
        clip = (length - 1 - start) // stride
        p = 1.0 - discount
        expected = {m: (1 - p) ** (m - 1) * p for m in range(1, clip)} | {clip: (1 - p) ** (clip - 1)}
        assert abs(sum(expected.values()) - 1.0) < 1e-12
        counts = np.bincount(offsets, minlength=clip + 1)
        assert counts[0] == 0 and counts.sum() == N_SAMPLES  # never the current state itself, never past the end
        for m, q in expected.items():
            _close(counts[m] / N_SAMPLES, q)
    # the uniform default is unchanged: uniform on the chain i, i + k, ... <= end
    uniform = ICVFSampler(dones, ICVFConfig(frame_stride=stride)).sample_goals(np.zeros(N_SAMPLES, int), rng, 1, 0, 0)
    counts = np.bincount(uniform // stride)
    for c in counts:
        _close(c / N_SAMPLES, 1.0 / ((length - 1) // stride + 1))


def test_an_unknown_trajectory_goal_law_is_refused():
    with pytest.raises(VivaError, match="icvf.traj_goal must be one of uniform, geometric"):
        ICVFConfig(traj_goal="poisson")
