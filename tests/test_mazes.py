import numpy as np
import pytest

from viva_lerobot.mazes import (
    D4RL_GOAL_CELL, MazeGrid, d4rl_to_gym_xy, eval_goal_xy, gym_to_d4rl_xy, near_goal,
)


@pytest.mark.parametrize("maze", ["umaze", "medium", "large"])
def test_cell_xy_matches_gymnasium_robotics(maze):
    from viva_lerobot.converters.pointmaze import make_pointmaze_env

    grid = MazeGrid.from_name(maze)
    env = make_pointmaze_env(maze)
    try:
        m = env.unwrapped.maze
        for cell in grid.free_cells:
            np.testing.assert_allclose(grid.cell_to_xy(cell), m.cell_rowcol_to_xy(cell), atol=1e-9)
        np.testing.assert_array_equal(grid.xy_to_cell(grid.cell_to_xy(grid.free_cells)), grid.free_cells)
    finally:
        env.close()


def test_bfs_distances_medium():
    grid = MazeGrid.from_name("medium")
    D = grid.cell_distances
    assert (D >= 0).all(), "medium maze is connected"
    np.testing.assert_array_equal(D, D.T)
    assert (np.diag(D) == 0).all()
    # Neighbouring free cells are one step apart.
    ids = {tuple(c): k for k, c in enumerate(grid.free_cells)}
    for (i, j), k in ids.items():
        for n in ((i + 1, j), (i, j + 1)):
            if n in ids:
                assert D[k, ids[n]] == 1
    # Hand-checked on the map: bottom-left (6, 1) to top-right (1, 6).
    # Path: (6,1)(6,2)(6,3)(5,3)(5,4)(4,4)(3,4)(2,4)(2,5)(1,5)(1,6) = 10 moves.
    assert D[ids[(6, 1)], ids[(1, 6)]] == 10
    # The paper's Medium task, D4RL's reset (1, 1) to goal (6, 6):
    # (1,1)(1,2)(2,2)(3,2)(3,3)(3,4)(4,4)(4,5)(4,6)(5,6)(6,6) = 10 moves.
    assert tuple(grid.eval_start_cell) == (1, 1) and tuple(grid.eval_goal_cell) == (6, 6)
    assert D[ids[(1, 1)], ids[(6, 6)]] == 10
    # Triangle inequality holds for BFS distances.
    assert (D[:, None, :] <= D[:, :, None] + D[None, :, :]).all()


def test_distance_is_bfs_times_cell_size():
    pm, ant = MazeGrid.from_name("large", "point"), MazeGrid.from_name("large", "ant")
    a, b = pm.cell_to_xy(pm.eval_start_cell), pm.cell_to_xy(pm.eval_goal_cell)
    d_point = pm.distance(a[None], b[None])[0]
    d_ant = ant.distance(ant.cell_to_xy(ant.eval_start_cell)[None], ant.cell_to_xy(ant.eval_goal_cell)[None])[0]
    assert d_ant == 4 * d_point
    # The paper's Large task, hand-counted on the map: (1,1)(2,1)(3,1)(3,2)(3,3)(3,4)(3,5)(3,6)
    # (4,6)(5,6)(5,7)(5,8)(6,8)(7,8)(7,9) = 14 moves.
    assert tuple(pm.eval_start_cell) == (1, 1) and tuple(pm.eval_goal_cell) == (7, 9)
    assert d_point == 14.0


def test_next_cell_walks_the_shortest_path():
    grid = MazeGrid.from_name("large")
    ids = {tuple(c): k for k, c in enumerate(grid.free_cells)}
    cell, goal = grid.eval_start_cell, grid.eval_goal_cell
    total = grid.cell_distances[ids[tuple(cell)], ids[tuple(goal)]]
    for step in range(total):
        nxt = grid.next_cell(cell, goal)
        assert np.abs(nxt - cell).sum() == 1, "moves to a 4-neighbour"
        assert grid.cell_distances[ids[tuple(nxt)], ids[tuple(goal)]] == total - step - 1
        cell = nxt
    assert tuple(cell) == tuple(goal)


def test_d4rl_frame_round_trip_and_goal():
    grid = MazeGrid.from_name("large", "ant")
    xy = np.random.default_rng(0).uniform(-20, 20, size=(50, 2))
    np.testing.assert_allclose(gym_to_d4rl_xy(grid, d4rl_to_gym_xy(grid, xy)), xy)
    # D4RL puts the reset cell (1, 1) at the origin and cell (i, j) at ((j-1)*4, (i-1)*4).
    np.testing.assert_allclose(gym_to_d4rl_xy(grid, grid.cell_to_xy(np.array([1, 1]))), [0, 0])
    np.testing.assert_allclose(gym_to_d4rl_xy(grid, grid.cell_to_xy(np.array(D4RL_GOAL_CELL["large"]))), [32, 24])


def test_near_goal_radius():
    g = eval_goal_xy(MazeGrid.from_name("medium"))
    pts = np.array([g, g + [0.99, 0], g + [0, 1.01]])
    assert near_goal(pts, g, 1.0).tolist() == [True, True, False]


def test_spread_start_cells_are_far_from_the_goal_and_spread():
    grid = MazeGrid.from_name("large")
    goal = grid.eval_goal_cell
    cells = grid.spread_start_cells(goal, 8, min_steps=6)
    assert cells.shape == (8, 2) and len({tuple(c) for c in cells}) == 8
    ids = grid._cell_id
    d = [grid.cell_distances[ids[r, c], ids[goal[0], goal[1]]] for r, c in cells]
    assert min(d) >= 6 and max(d) == grid.cell_distances[:, ids[goal[0], goal[1]]].max()  # the farthest included
    assert not grid.walls[cells[:, 0], cells[:, 1]].any()
