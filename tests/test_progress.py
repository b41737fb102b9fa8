"""`viva-progress` (RA-BC progress for lerobot-train) and `viva-report-card`, through LeRobot's own code.

The data are real LeRobot datasets written by lerobot's `LeRobotDataset.create` / `add_frame` /
`save_episode`; the value is trained by the real `viva-train`. The progress file is read by
lerobot 0.6.1's own `make_sample_weighter` / `RABCWeights`, which weight real `LeRobotDataset`
batches; the report card scores episodes through lerobot's `make_reward_model`,
`make_reward_pre_post_processors` and `LeRobotDataset`. Expected numbers are computed
independently: V from `ICVFValue.value` on the frames `EpisodeIndex` reads, AUROC by hand.
"""

from __future__ import annotations

import json
import shutil
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import torch
from conftest import FOREIGN_CAMERA, ROOT
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.sample_weighting import SampleWeightingConfig, UniformWeighter, make_sample_weighter
from scipy.stats import spearmanr
from torch.utils.data import DataLoader

from viva_lerobot import diagnostics as D
from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.scripts import progress as P
from viva_lerobot.scripts import report_card as RC

LENGTH, EPISODES = 20, 12
GOAL = [1.0, 0.0]  # where the good episodes end


def write_good_bad(root: Path) -> Path:
    """Even episodes are good: x goes 0 -> 1 and `next.success` is set at the end; odd ones are bad:
    x goes 0 -> 0.5 and back to 0, never succeeding. y is a constant per episode. Written by lerobot."""
    ds = LeRobotDataset.create(repo_id="test/good_bad", fps=10, root=root, robot_type="toy", use_videos=False, features={
        F.OBS_STATE: {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        F.ACTION: {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]},
        F.SUCCESS: {"dtype": "bool", "shape": (1,), "names": None}})
    rng = np.random.default_rng(0)
    t = np.arange(LENGTH) / (LENGTH - 1)
    for e in range(EPISODES):
        good = e % 2 == 0
        x = t if good else 0.5 - np.abs(t - 0.5)
        s = np.stack([x, np.full(LENGTH, rng.uniform(-0.2, 0.2))], 1).astype(np.float32)
        a = np.diff(s, axis=0, append=s[-1:]).astype(np.float32)
        for i in range(LENGTH):
            ds.add_frame({F.OBS_STATE: s[i], F.ACTION: a[i], F.SUCCESS: np.array([good and i == LENGTH - 1]),
                          "task": "reach x = 1"})
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="module")
def good_bad(tmp_path_factory) -> Path:
    return write_good_bad(tmp_path_factory.mktemp("good_bad") / "good_bad")


@pytest.fixture(scope="module")
def good_bad_value(good_bad, tmp_path_factory) -> Path:
    """A small state value trained for 400 steps (~15 s here) by the real viva-train on `good_bad`."""
    from viva_lerobot.scripts.train import main

    out = tmp_path_factory.mktemp("gb_value") / "run"
    main([f"--config_path={ROOT / 'recipes' / 'icvf_pointmaze_corrupt.yaml'}", f"--dataset.root={good_bad}",
          f"--dataset.cache_dir={out.parent / 'cache'}", f"--output_dir={out}", "--model.hidden_dims=[32,32]",
          "--mixed_precision='no'", "--optimizer.batch_size=64", "--optimizer.lr=1e-3", "--icvf.frame_stride=1",
          "--steps=400", "--log_freq=100", "--save_freq=400", "--eval.every=0", "--tracker=none", "--num_workers=0",
          "--torch_threads=1"])
    return out / "final"


def _values(value_dir: Path, root: Path, goal=None) -> tuple[EpisodeIndex, list[np.ndarray]]:
    """V(s_t, g) per episode, computed apart from viva-progress (g: `goal`, or the episode's last frame)."""
    value = ICVFValue.from_pretrained(value_dir).eval()
    index = EpisodeIndex([root], keys=[F.OBS_STATE], progress=False)
    out = []
    for s, t in zip(index.ep_start, index.ep_end):
        obs = index.get(F.OBS_STATE, np.arange(s, t))
        g = np.asarray(goal if goal is not None else obs[-1], np.float32)
        out.append(value.value(obs, g[None]).float().numpy())
    return index, out


def _policy(chunk_size: int):
    """What make_sample_weighter reads of a policy: its config's chunk_size (a real ACTConfig)."""
    from lerobot.policies.act.configuration_act import ACTConfig

    return types.SimpleNamespace(config=ACTConfig(chunk_size=chunk_size, n_action_steps=chunk_size))


# ----------------------------------------------------------------------------- viva-progress
def test_progress_file_has_lerobots_columns_and_provenance(good_bad, good_bad_value, tmp_path):
    out = tmp_path / "p.parquet"
    result = P.progress(P.ProgressConfig(value=P.ValuePathConfig(good_bad_value),
                                         dataset=P.ProgressDatasetConfig(good_bad), output_path=out,
                                         normalise="episode", goal_per_episode=True))  # TOPReward's form
    df = pd.read_parquet(out)
    assert list(df.columns) == list(P.PROGRESS_COLUMNS)
    assert [str(df[c].dtype) for c in df.columns] == ["int64"] * 3 + ["float32"] * 2
    ds = LeRobotDataset("test/good_bad", root=good_bad)
    hf = ds.hf_dataset.with_format("numpy")
    np.testing.assert_array_equal(df["index"], hf["index"])
    np.testing.assert_array_equal(df["episode_index"], hf["episode_index"])
    np.testing.assert_array_equal(df["frame_index"], hf["frame_index"])
    np.testing.assert_array_equal(df["progress_sparse"], df["progress_dense"])
    # Per episode: min-max of V toward the episode's own last frame, exactly 0 and 1 at the extremes.
    _, values = _values(good_bad_value, good_bad)
    for e, v in enumerate(values):
        p = df[df.episode_index == e]["progress_sparse"].to_numpy()
        np.testing.assert_allclose(p, (v - v.min()) / (v.max() - v.min()), atol=1e-5)
        assert p.min() == 0.0 and p.max() == 1.0
    meta = pq.read_schema(out).metadata
    assert meta[b"reward_model_path"].decode() == str(good_bad_value.resolve())
    prov = P.read_provenance(out)
    assert prov == result["provenance"]
    assert prov["value"]["path"] == str(good_bad_value.resolve()) and prov["value"]["steps"] == 400
    assert prov["goal"]["source"] == "episode_end"
    assert prov["viva_lerobot_version"] and prov["dataset"]["fingerprint"] and prov["dataset"]["frames"] == 240
    assert "normalize_rewards" in prov["progress"]


def test_progress_toward_one_goal_rises_along_the_good_episodes(good_bad, good_bad_value, tmp_path):
    out = tmp_path / "p.parquet"
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.state={GOAL}",
            f"--output_path={out}", "--normalise=episode"])
    df = pd.read_parquet(out)
    _, values = _values(good_bad_value, good_bad, GOAL)
    rising = 0
    for e, v in enumerate(values):
        p = df[df.episode_index == e]["progress_sparse"].to_numpy()
        np.testing.assert_array_equal(np.sign(np.diff(p)), np.sign(np.diff(v)))  # an increasing map of V
        if e % 2 == 0:
            assert spearmanr(p, np.arange(LENGTH)).statistic > 0.95 and p[-1] == 1.0
            if np.all(np.diff(v) > 0):  # where the value rises at every step, so does the progress
                assert np.all(np.diff(p) > 0) and p[0] == 0.0
                rising += 1
        else:  # up to x = 0.5 and back: the peak is in the middle, both ends are low
            assert p[LENGTH // 2 - 1:LENGTH // 2 + 1].max() == 1.0 and max(p[0], p[-1]) < 0.1
    assert rising >= 2
    assert P.read_provenance(out)["goal"] == {"source": "state", "state": GOAL}


def test_lerobots_rabc_weights_follow_the_value(good_bad, good_bad_value, tmp_path):
    """make_sample_weighter / RABCWeights (lerobot 0.6.1) read the file and weight real LeRobotDataset
    batches: frames of episodes that move toward the goal weigh more than uniform, the others less."""
    out = tmp_path / "p.parquet"
    # The goal: the last frame of a good episode, taken from the dataset itself.
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.dataset.root={good_bad}",
            "--goal.episode=0", "--goal.frame=-1", f"--output_path={out}"])
    assert P.read_provenance(out)["goal"]["source"] == "dataset"
    ds = LeRobotDataset("test/good_bad", root=good_bad)
    batch = next(iter(DataLoader(ds, batch_size=len(ds), shuffle=False)))
    good = (batch["episode_index"] % 2 == 0).numpy()
    device = torch.device("cpu")
    for head in ("sparse", "dense"):
        weighter = make_sample_weighter(SampleWeightingConfig(type="rabc", progress_path=str(out), head_mode=head),
                                        _policy(4), device)
        assert weighter.get_stats()["num_frames"] == len(ds)
        w, stats = weighter.compute_batch_weights(batch)
        w = w.numpy()
        assert w.shape == (len(ds),) and abs(w.sum() - len(ds)) < 1e-2  # RABCWeights normalises to the batch size
        uniform = UniformWeighter(device).compute_batch_weights(batch)[0].numpy()
        assert np.all(uniform == 1.0) and not np.allclose(w, uniform)
        assert w[good].mean() > 1.15 and w[~good].mean() < 0.85, (w[good].mean(), w[~good].mean())
        # In a bad episode the second half moves away from the goal: RA-BC gives those frames 0 (those
        # whose chunk of 4 ends inside the episode; RABCWeights compares the last few with the last frame).
        fi = batch["frame_index"].numpy()
        back = (~good) & (fi >= LENGTH // 2) & (fi <= LENGTH - 1 - 4)
        assert np.all(w[back] == 0.0) and stats["num_zero_weight"] >= back.sum()
    # A shuffled batch of 32: the same weights frame by frame up to the batch normalisation.
    small = next(iter(DataLoader(ds, batch_size=32, shuffle=True, generator=torch.Generator().manual_seed(0))))
    ws = weighter.compute_batch_weights(small)[0].numpy()
    raw = weighter._compute_weights(np.array([weighter._compute_delta(int(i)) for i in small["index"]], np.float32))
    np.testing.assert_allclose(ws, raw * 32 / (raw.sum() + 1e-6), rtol=1e-5)


def _rabc_means(progress_path: Path, root: Path, chunk: int = 4) -> tuple[float, float]:
    """Mean RA-BC weight (lerobot's make_sample_weighter / RABCWeights on a real LeRobotDataset batch) of the
    successful (even) and the failed (odd) episodes' frames."""
    ds = LeRobotDataset("test/good_bad", root=root)
    batch = next(iter(DataLoader(ds, batch_size=len(ds), shuffle=False)))
    good = (batch["episode_index"] % 2 == 0).numpy()
    weighter = make_sample_weighter(SampleWeightingConfig(type="rabc", progress_path=str(progress_path)),
                                    _policy(chunk), torch.device("cpu"))
    w = weighter.compute_batch_weights(batch)[0].numpy()
    return float(w[good].mean()), float(w[~good].mean())


RABC_FIGURES: dict[str, tuple[float, float]] = {}  # quoted in docs/lerobot.md


def test_the_default_progress_tells_successes_from_failures_in_rabc(good_bad, good_bad_value, tmp_path):
    """Under the defaults (no goal given): the task's goal, from the success labels (the frame the first successful
    episode's successful step reached), and one normalisation over the dataset. LeRobot's RABCWeights then gives
    the successful episodes a clearly higher mean weight than the failed ones; TOPReward's per-episode form (each
    episode toward its own end, normalised within it) barely tells them apart, since every episode rises to 1."""
    default, topreward = tmp_path / "default.parquet", tmp_path / "topreward.parquet"
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--output_path={default}"])
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--output_path={topreward}",
            "--normalise=episode", "--goal_per_episode=true"])
    prov = P.read_provenance(default)
    assert prov["goal"]["source"] == "task_success" and prov["goal"]["episode"] == 0
    assert prov["goal"]["frame"] == LENGTH - 1 and prov["goal"]["label"] == "next.success set"
    assert prov["normalise"] == "dataset"
    p = pd.read_parquet(default)["progress_sparse"].to_numpy()
    assert p.min() == 0.0 and p.max() == 1.0  # one min-max over all frames, not per episode
    good, bad = _rabc_means(default, good_bad)
    tr_good, tr_bad = _rabc_means(topreward, good_bad)
    RABC_FIGURES.update(default=(good, bad), topreward=(tr_good, tr_bad))
    print(f"\nRA-BC mean weight, successes / failures: default {good:.3f} / {bad:.3f}, "
          f"per-episode {tr_good:.3f} / {tr_bad:.3f}")
    assert good > 1.3 and bad < 0.7 and good - bad > 0.6, (good, bad)
    assert good - bad > (tr_good - tr_bad) + 0.15, ((good, bad), (tr_good, tr_bad))  # 0.78 against 0.50 seen


def test_a_goal_at_a_success_frame_and_gym_manipulators_reward_label(good_bad, good_bad_value, tmp_path):
    """--goal.at_success takes the frame a successful step reached; a dataset labelled by next.reward > 0 (what
    gym_manipulator records) is read as one labelled by next.success."""
    from viva_lerobot.data import labels

    index = EpisodeIndex([good_bad], keys=[F.OBS_STATE, F.SUCCESS], progress=False)
    assert labels.success_frame(index, -1) == LENGTH - 1  # episode 0 succeeds at its last step: its last frame
    assert labels.success_frame(index, 2) == 2 * LENGTH + LENGTH - 1
    with pytest.raises(Exception, match="episode 1 never succeeds"):
        labels.success_frame(index, 1)
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.dataset.root={good_bad}",
            "--goal.episode=2", "--goal.at_success=true", f"--output_path={a}"])
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.dataset.root={good_bad}",
            "--goal.episode=2", "--goal.frame=-1", f"--output_path={b}"])
    pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b))  # the same frame
    # The report card's --goal.at_success: the same frame, handed to its reward model as an episode and a frame.
    from viva_lerobot.scripts.report_card import GoalConfig, viva_config_from_value

    goal = GoalConfig(dataset=P.ProgressDatasetConfig(good_bad), episode=-1, at_success=True)
    assert labels.success_goal(good_bad, None, -1) == (0, LENGTH - 1)
    rm = viva_config_from_value(good_bad_value, goal)
    assert (rm.goal_dataset_root, rm.goal_episode, rm.goal_frame) == (str(good_bad), 0, LENGTH - 1)
    with pytest.raises(Exception, match="at_success=true: .*episode 1 never succeeds"):
        viva_config_from_value(good_bad_value, GoalConfig(dataset=P.ProgressDatasetConfig(good_bad), episode=1,
                                                          at_success=True))
    # next.reward > 0 as the label: the same successes
    rewarded = tmp_path / "rewarded"
    ds = LeRobotDataset.create(repo_id="test/rewarded", fps=10, root=rewarded, use_videos=False, features={
        F.OBS_STATE: {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        F.REWARD: {"dtype": "float32", "shape": (1,), "names": None}})
    src = EpisodeIndex([good_bad], keys=[F.OBS_STATE, F.SUCCESS], progress=False)
    flags = src.get(F.SUCCESS, np.arange(src.num_frames)).reshape(-1)
    for e, (s, t) in enumerate(zip(src.ep_start, src.ep_end)):
        for i in range(s, t):
            ds.add_frame({F.OBS_STATE: src.get(F.OBS_STATE, np.array([i]))[0],
                          F.REWARD: np.array([float(flags[i])], np.float32), "task": "reach"})
        ds.save_episode()
    ds.finalize()
    ridx = EpisodeIndex([rewarded], keys=[F.OBS_STATE, F.REWARD], progress=False)
    got, name = labels.episode_successes(ridx)
    assert name == "next.reward > 0" and got.tolist() == [e % 2 == 0 for e in range(EPISODES)]


def test_goal_file_npy_equals_goal_state_and_replacing_is_atomic(good_bad, good_bad_value, tmp_path):
    np.save(tmp_path / "goal.npy", np.asarray(GOAL, np.float32))
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.state={GOAL}", f"--output_path={a}"])
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--goal.file={tmp_path / 'goal.npy'}",
            f"--output_path={b}"])
    pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b))
    goal = P.read_provenance(b)["goal"]
    assert goal["source"] == "file" and len(goal["sha256"]) == 64
    # Replacing a file: the new one is whole and no temporary file is left beside it.
    P.main([f"--value.path={good_bad_value}", f"--dataset.root={good_bad}", f"--output_path={b}"])
    assert P.read_provenance(b)["goal"]["source"] == "task_success"  # the default where success is labelled
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.parquet", "goal.npy"]


@pytest.mark.parametrize("args, words", [
    ([], "--value.path is required"),
    (["--value.path={value}"], "--dataset.root is required"),
    (["--value.path={value}", "--dataset.root={root}", "--goal.state=[1.0,2.0,3.0]"], "shape"),
    (["--value.path={root}", "--dataset.root={root}"], "not a saved value"),
    (["--value.path={value}", "--dataset.root={root}", "--goal.file={root}/none.png"], "not found"),
])
def test_bad_settings_are_one_line_and_exit_2(good_bad, good_bad_value, tmp_path, capsys, args, words):
    out = tmp_path / "p.parquet"  # an older progress file of viva-progress's own (one it may replace)
    P.write_progress_parquet(out, np.arange(3), np.zeros(3), np.arange(3), np.ones(3), {"value": {"path": "older"}})
    older = out.read_bytes()
    argv = [a.format(value=good_bad_value, root=good_bad) for a in args] + [f"--output_path={out}"]
    with pytest.raises(SystemExit) as e:
        P.main(argv)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and err.startswith("viva-progress: error:") and words in err
    assert out.read_bytes() == older  # a failed run leaves the old file alone


# ----------------------------------------------------------------------------- the report card
def test_voc_and_auroc_on_known_cases():
    assert D.value_order_correlation([0.1, 0.5, 0.7, 2.0]) == pytest.approx(1.0)
    assert D.value_order_correlation([3, 2, 1]) == pytest.approx(-1.0)
    assert D.value_order_correlation([1, 1, 1]) == 0.0 and D.value_order_correlation([4]) == 0.0
    assert D.value_order_correlation([0, 2, 1, 3]) == pytest.approx(0.8)  # 1 - 6 * 2 / (4 * 15)
    # Successes {0.9, 0.8} against failures {0.8, 0.3}: of the 4 pairs, 3 are ordered and 1 tied: 3.5 / 4.
    assert D.auroc([0.9, 0.8, 0.8, 0.3], [True, False, True, False]) == 0.875
    assert D.auroc([1, 2, 3], [False, False, True]) == 1.0 and D.auroc([1, 2, 3], [True, False, False]) == 0.0
    assert np.isnan(D.auroc([1, 2], [True, True]))
    fpr, tpr = D.roc_curve_points([0.9, 0.8, 0.8, 0.3], [True, False, True, False])
    assert np.trapezoid(tpr, fpr) == pytest.approx(0.875)  # the curve in the PNG has that area


def _card(argv, tmp_path) -> dict:
    out = tmp_path / f"card{len(list(tmp_path.glob('card*')))}"
    RC.main([*argv, f"--output_dir={out}"])
    card = json.loads((out / "report_card.json").read_text())
    card["png"] = out / "report_card.png"
    return card


def test_report_card_of_viva_icvf(good_bad, good_bad_value, tmp_path):
    value = tmp_path / "value"
    shutil.copytree(good_bad_value, value)  # the card adds its evaluation to the value's model card
    card = _card([f"--value.path={value}", f"--goal.state={GOAL}", f"--dataset.root={good_bad}"], tmp_path)
    _, values = _values(good_bad_value, good_bad, GOAL)
    for e, v in enumerate(values):  # the score is V(s, g) itself, frame by frame
        ep = card["episodes"][str(e)]
        np.testing.assert_allclose(ep["scores"], v, rtol=1e-5, atol=1e-5)
        assert ep["success"] == (e % 2 == 0) and ep["voc"] == pytest.approx(spearmanr(v, np.arange(LENGTH)).statistic)
    assert card["num_success"] == card["num_failure"] == 6
    assert card["voc_success_mean"] > 0.95 and abs(card["voc_failure_mean"]) < 0.2
    assert card["voc_mean"] == pytest.approx(np.mean([card["voc_success_mean"], card["voc_failure_mean"]]))
    ends = [v[-1] for v in values]
    assert card["auroc_end"] == D.auroc(ends, [e % 2 == 0 for e in range(EPISODES)]) == 1.0
    assert card["reward_model"] == {"type": "viva_icvf", "path": str(value), "score": "V(s, g)",
                                    "goal": {"goal_state": GOAL}}
    import matplotlib.image

    assert matplotlib.image.imread(card["png"]).shape[:2] == (462, 1210)
    evaluations = json.loads((value / "value_card.json").read_text())["evaluations"]
    assert evaluations["report card local/good_bad"]["metrics"]["auroc_end"] == 1.0
    assert "report_card.png" in (value / "README.md").read_text()

    # Held-out episodes and explicit labels: the same numbers for the episodes kept.
    sub = _card([f"--value.path={value}", f"--goal.state={GOAL}", f"--dataset.root={good_bad}", "--episodes=[1,2,5,8]",
                 "--success_episodes=[2,8]"], tmp_path)
    assert sorted(sub["episodes"]) == ["1", "2", "5", "8"] and sub["auroc_end"] == 1.0
    for e in ("1", "2", "5", "8"):
        np.testing.assert_allclose(sub["episodes"][e]["scores"], card["episodes"][e]["scores"], rtol=1e-6)


def test_report_card_reads_any_lerobot_reward_model_the_same_way(good_bad, good_bad_value, tmp_path):
    """viva_icvf as LeRobot's --reward_model.type=..., and saved by save_pretrained and read back with
    --reward_model.path=DIR (lerobot-train's flags): the same numbers as --value.path. Its env-reward
    settings do not enter the score."""
    from lerobot.rewards import make_reward_model, make_reward_model_config

    base = _card([f"--value.path={good_bad_value}", f"--goal.state={GOAL}", f"--dataset.root={good_bad}"], tmp_path)
    typed = _card(["--reward_model.type=viva_icvf", f"--reward_model.value_path={good_bad_value}",
                   f"--reward_model.goal_state={GOAL}", "--reward_model.beta=0.3", "--reward_model.reward_shift=-1",
                   f"--dataset.root={good_bad}"], tmp_path)
    saved = tmp_path / "saved_rm"
    make_reward_model(make_reward_model_config("viva_icvf", value_path=str(good_bad_value), goal_state=GOAL,
                                               device="cpu")).save_pretrained(saved)
    loaded = _card([f"--reward_model.path={saved}", f"--dataset.root={good_bad}"], tmp_path)
    for c in (typed, loaded):
        for k in ("voc_mean", "voc_success_mean", "voc_failure_mean", "auroc_end"):
            assert c[k] == pytest.approx(base[k], abs=1e-6)
    assert loaded["reward_model"]["path"] == str(saved)


def test_report_card_of_a_lerobot_reward_model_built_from_its_own_config(good_bad, tmp_path, capsys):
    """SARM, LeRobot's own reward model, built from its config (untrained: no weights can be downloaded),
    saved and read back from disk through the same path. Here its pre-processor cannot be built: it
    encodes frames with CLIP (transformers and the openai/clip-vit-base-patch32 weights from the hub);
    the card says so in one line after the weights were loaded."""
    from lerobot.rewards import make_reward_model, make_reward_model_config
    from lerobot.utils.import_utils import _transformers_available

    cfg = make_reward_model_config("sarm", image_key="observation.images.front", hidden_dim=32, num_heads=2,
                                   num_layers=1, device="cpu")
    model = make_reward_model(cfg)
    model.save_pretrained(tmp_path / "sarm")
    cfg.pretrained_path = str(tmp_path / "sarm")
    again = make_reward_model(cfg)  # lerobot's own loading from disk, as the card does it
    for k, v in model.state_dict().items():
        torch.testing.assert_close(again.state_dict()[k], v)
    if _transformers_available:
        pytest.skip("transformers is installed: SARM's pre-processor would download CLIP from the hub")
    with pytest.raises(SystemExit) as e:
        RC.main([f"--reward_model.path={tmp_path / 'sarm'}", f"--dataset.root={good_bad}",
                 f"--output_dir={tmp_path / 'card'}"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("viva-report-card: error: cannot build the processors of the reward model 'sarm'")
    assert "(its weights loaded)" in err and "transformers" in err


@pytest.mark.parametrize("args, words", [
    (["--dataset.root={root}"], "give one model"),
    (["--value.path={value}", "--dataset.root={root}"], "one goal"),
    (["--value.path={value}", "--goal.state=[1.0,0.0]", "--dataset.root={root}", "--episodes=[99]"], "has episodes"),
    (["--value.path={value}", "--goal.state=[1.0,0.0]", "--dataset.root={root}", "--success_key=next.done"],
     "no next.done to label"),
    (["--reward_model.path={root}/none", "--dataset.root={root}"], "not a folder"),
])
def test_report_card_bad_settings_are_one_line(good_bad, good_bad_value, tmp_path, capsys, args, words):
    with pytest.raises(SystemExit) as e:
        RC.main([a.format(value=good_bad_value, root=good_bad) for a in args] + [f"--output_dir={tmp_path / 'c'}"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and err.startswith("viva-report-card: error:"), err
    assert words in err, err


def test_an_image_value_on_a_camera_of_a_dataset_lerobot_wrote(foreign_dataset, foreign_image_value, tmp_path):
    """An image value (4 steps of viva-train on the `front` camera): the goal as a dataset frame or as a
    png of that frame gives the same progress file, and the report card's scores, read from LeRobot's
    float (3, H, W) batches through viva_icvf's pre-processor, are V of the uint8 frames."""
    from PIL import Image

    key = FOREIGN_CAMERA
    value_dir = tmp_path / "value"
    shutil.copytree(foreign_image_value, value_dir)  # the card adds its evaluation to the value's model card
    index = EpisodeIndex([foreign_dataset], keys=[key], progress=False)
    goal = index.get(key, np.array([index.ep_end[1] - 1]))[0]
    Image.fromarray(goal).save(tmp_path / "goal.png")
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    P.main([f"--value.path={value_dir}", f"--dataset.root={foreign_dataset}", f"--goal.dataset.root={foreign_dataset}",
            "--goal.episode=1", f"--output_path={a}"])
    P.main([f"--value.path={value_dir}", f"--dataset.root={foreign_dataset}", f"--goal.file={tmp_path / 'goal.png'}",
            f"--output_path={b}"])
    pa, pb = pd.read_parquet(a), pd.read_parquet(b)
    pd.testing.assert_frame_equal(pa, pb)
    value = ICVFValue.from_pretrained(value_dir).eval()
    v = [value.value(index.get(key, np.arange(s, t)), goal[None]).float().numpy()
         for s, t in zip(index.ep_start, index.ep_end)]
    allv = np.concatenate(v)  # the default normalisation: one min-max over the whole dataset
    for e, ve in enumerate(v):
        p = pa[pa.episode_index == e]["progress_sparse"].to_numpy()
        np.testing.assert_allclose(p, (ve - allv.min()) / (allv.max() - allv.min()), atol=1e-4)
    card = _card([f"--value.path={value_dir}", f"--goal.file={tmp_path / 'goal.png'}", f"--dataset.root={foreign_dataset}",
                  "--success_episodes=[1]"], tmp_path)
    for e, ve in enumerate(v):
        np.testing.assert_allclose(card["episodes"][str(e)]["scores"], ve, rtol=1e-4, atol=1e-5)
    assert card["auroc_end"] == D.auroc([ve[-1] for ve in v], [False, True, False])
