"""Value diagnostics: the metrics must separate a perfect value from a useless one."""

import json

import numpy as np
import pytest

from viva_lerobot import diagnostics as D
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.mazes import MazeGrid


@pytest.fixture(scope="module")
def frame_and_states():
    grid = MazeGrid.from_name("medium")
    rng = np.random.default_rng(0)
    states = np.concatenate([D.sample_free_xy(grid, 500, rng), rng.normal(0, 1, (500, 2))], 1).astype(np.float32)
    return D.MazeFrame(grid, d4rl=False), states


def test_perfect_and_random_values(frame_and_states):
    frame, states = frame_and_states
    removed = {"goal": [2.5, 2.5], "radius": 1.0}
    perfect = lambda s, g: -frame.distance(s[:, :2], g[:, :2])  # noqa: E731
    rng = np.random.default_rng(1)
    noise = lambda s, g: rng.normal(size=len(s))  # noqa: E731
    euclid = lambda s, g: -np.linalg.norm(s[:, :2] - g[:, :2], axis=1)  # noqa: E731
    good = D.maze_value_metrics(perfect, states, frame, removed, num_pairs=2000)
    bad = D.maze_value_metrics(noise, states, frame, removed, num_pairs=2000)
    mid = D.maze_value_metrics(euclid, states, frame, removed, num_pairs=2000)
    assert good["spearman_all"] == pytest.approx(1.0) and good["spearman_removed"] == pytest.approx(1.0)
    assert abs(bad["spearman_all"]) < 0.1 and abs(bad["spearman_removed"]) < 0.1
    # Straight-line distance ignores the walls: correlated but clearly below the true distance.
    assert 0.3 < mid["spearman_all"] < 0.95


def test_removed_region_pairs_have_goals_near_the_goal(frame_and_states):
    frame, _ = frame_and_states
    pts = D.sample_xy_near(frame.grid, np.array([2.5, 2.5]), 1.0, 500, np.random.default_rng(0))
    assert (np.linalg.norm(pts - [2.5, 2.5], axis=1) <= 1.0).all()
    cells = frame.grid.xy_to_cell(pts)
    assert not frame.grid.walls[cells[:, 0], cells[:, 1]].any()


def test_heatmap_and_episode_curves(tmp_path, frame_and_states):
    frame, states = frame_and_states
    perfect = lambda s, g: -frame.distance(s[:, :2], g[:, :2])  # noqa: E731
    V, Dist, extent = D.heatmap_arrays(perfect, states, frame, np.array([2.5, 2.5]))
    assert V.shape == Dist.shape == (64, 64)
    np.testing.assert_allclose(V[np.isfinite(V)], -Dist[np.isfinite(Dist)])
    assert np.isnan(V).sum() == frame.grid.walls.sum() * 64  # NaN exactly on wall cells
    D.plot_heatmap(tmp_path / "h.png", V, Dist, extent, np.array([2.5, 2.5]), (np.array([2.5, 2.5]), 1.0))
    assert (tmp_path / "h.png").stat().st_size > 10_000
    # A walk along x: the value toward the end frame rises with t, toward the start it falls.
    obs = np.stack([np.linspace(0, 1, 30), np.zeros(30)], 1)
    curves = D.episode_curves(lambda s, g: -np.abs(s[:, 0] - g[:, 0]), obs)
    assert curves["spearman_time"] == pytest.approx(1.0)
    assert curves["spearman"]["start"] == pytest.approx(1.0)
    assert curves["spearman"]["middle"] == pytest.approx(1.0, abs=0.01)  # float ties of |x_t - x_mid|
    assert curves["curves"]["end"]["values"][-1] == 0.0


def test_eval_value_command_on_a_real_saved_value(tmp_path, pointmaze_small):
    """viva-eval-value on a saved (untrained) value and a converted maze dataset writes the files."""
    from viva_lerobot.icvf.config import MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.scripts.eval_value import main

    model = ICVFValue(MonolithicConfig(obs_key="observation.state", obs_shape=[4], hidden_dims=[32, 32]))
    model.save_pretrained(tmp_path / "v")
    out = tmp_path / "eval"
    main([f"--value.path={tmp_path / 'v'}", f"--dataset.root={pointmaze_small}", f"--output_dir={out}",
          "--num_pairs=500", "--episodes=[0,1]"])
    m = json.loads((out / "value_metrics.json").read_text())
    assert {"spearman_all", "spearman_removed", "spearman_time"} <= set(m)
    assert m["removed_region"]["radius"] == 1.0
    assert (out / "value_heatmap.png").exists() and (out / "value_curves_ep1.png").exists()
    index = EpisodeIndex([pointmaze_small])
    assert m["episodes"]["0"]["length"] == int(index.ep_end[0] - index.ep_start[0])


def test_greedy_ascent_finds_the_goal_only_without_false_peaks():
    """Climbing V over the cell graph: the true (BFS) distance reaches the goal from every cell, for the
    evaluation goal and for random goals; the straight-line distance, which ignores the walls, stops at
    cells whose neighbours are all farther in a straight line (a false peak) in the large maze."""
    grid = MazeGrid.from_name("large")
    frame = D.MazeFrame(grid, d4rl=False)
    rng = np.random.default_rng(0)
    states = np.concatenate([D.sample_free_xy(grid, 200, rng), rng.normal(0, 1, (200, 2))], 1).astype(np.float32)
    perfect = lambda s, g: -frame.distance(s[:, :2], g[:, :2])  # noqa: E731
    euclid = lambda s, g: -np.linalg.norm(s[:, :2] - g[:, :2], axis=1)  # noqa: E731
    good = D.greedy_ascent_metrics(perfect, states, frame)
    assert good["greedy_eval_goal"] == 1.0 and good["greedy_random_goals"] == 1.0 and good["false_peaks"] == []
    assert good["greedy_cells"] == len(grid.free_cells) and good["greedy_random_goal_count"] == 20
    bad = D.greedy_ascent_metrics(euclid, states, frame)
    assert bad["greedy_eval_goal"] < 1.0 and bad["false_peaks"], bad
    for cell in bad["false_peaks"]:  # each is a local maximum of the straight-line value, not the goal
        assert not grid.walls[cell[0], cell[1]] and cell != list(grid.eval_goal_cell)
    # By hand, on the cells of a corridor: values rising to the goal at one end, with a bump at cell 2.
    corridor = MazeGrid(name="corridor", walls=np.array([[1] * 7, [1, 0, 0, 0, 0, 0, 1], [1] * 7], bool), cell_size=1.0)
    v = np.array([0.0, 1.0, 0.5, 0.7, 2.0])  # free cells (1,1)..(1,5); goal (1,5), a bump at (1,2)
    end = D.greedy_ascent(corridor, v)
    # cells 0-2 climb to the bump at cell 1 (cell 2's higher neighbour is cell 1: 1.0 > 0.7); 3-4 reach the goal
    assert end.tolist() == [1, 1, 1, 4, 4]
