"""Value diagnostics: how well a frozen V(s, g) orders states by their true distance to a goal.

- Mazes: Spearman rank correlation between V(s, g) and minus the BFS shortest-path distance over
  random pairs, over the whole maze and for goals inside the region the corruption removed; greedy
  ascent of V over the cell graph (from how many cells an agent that climbs V reaches the goal, and
  the false peaks where it stops instead); and a heatmap of V over the xy plane for one goal beside the
  true distance.
- Any dataset: V(s_t, g) along an episode for goals at its start, middle and end, and its rank
  correlation with minus the number of steps to the goal.
- The report card (`viva-report-card`): the value-order correlation of any per-frame score along
  an episode (VOC, OpenGVL's / Robometer's) and the AUROC of the end-of-episode score between
  successful and failed episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from viva_lerobot.mazes import MazeGrid, d4rl_to_gym_xy, eval_goal_xy, gym_to_d4rl_xy


@dataclass
class MazeFrame:
    """A maze and the coordinate frame its dataset was recorded in."""

    grid: MazeGrid
    d4rl: bool

    @classmethod
    def from_meta(cls, extra: dict) -> "MazeFrame | None":
        if "maze" not in extra:
            return None
        return cls(MazeGrid.from_name(extra["maze"], extra.get("robot", "point")), extra.get("coordinates") == "d4rl")

    def to_gym(self, xy):
        return d4rl_to_gym_xy(self.grid, xy) if self.d4rl else np.asarray(xy, np.float64)[..., :2]

    def from_gym(self, xy):
        return gym_to_d4rl_xy(self.grid, xy) if self.d4rl else np.asarray(xy, np.float64)[..., :2]

    def distance(self, xy_a, xy_b) -> np.ndarray:
        return self.grid.distance(self.to_gym(xy_a), self.to_gym(xy_b))


def sample_free_xy(grid: MazeGrid, n: int, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    """Uniform points inside free cells (gymnasium frame), `margin` cells away from the cell edges."""
    cells = grid.free_cells[rng.integers(len(grid.free_cells), size=n)]
    centers = grid.cell_to_xy(cells)
    return centers + rng.uniform(-(0.5 - margin), 0.5 - margin, size=(n, 2)) * grid.cell_size


def sample_xy_near(grid: MazeGrid, goal_gym: np.ndarray, radius: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform free-space points within `radius` of `goal_gym` (rejection sampling)."""
    out = []
    while sum(len(o) for o in out) < n:
        pts = goal_gym + rng.uniform(-radius, radius, size=(4 * n, 2))
        cells = grid.xy_to_cell(pts)
        inside = np.linalg.norm(pts - goal_gym, axis=1) <= radius
        free = ~grid.walls[cells[:, 0], cells[:, 1]]
        out.append(pts[inside & free])
    return np.concatenate(out)[:n]


def with_xy(base_states: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Dataset states with their xy replaced (the method's goal construction for state mazes)."""
    s = np.array(base_states, dtype=np.float32, copy=True)
    s[:, :2] = xy
    return s


def spearman(a, b) -> float:
    r = spearmanr(np.asarray(a, np.float64), np.asarray(b, np.float64)).statistic
    return float(r) if np.isfinite(r) else 0.0


def maze_value_metrics(value_fn, states: np.ndarray, frame: MazeFrame, removed: dict | None,
                       num_pairs: int = 4000, seed: int = 0) -> dict:
    """Spearman(V(s, g), -d(s, g)) over random pairs; `removed` = {"goal", "radius"} of the corruption."""
    rng = np.random.default_rng(seed)
    grid = frame.grid

    def pairs(g_gym):
        s_gym = sample_free_xy(grid, len(g_gym), rng)
        base = states[rng.integers(len(states), size=(2, len(g_gym)))]
        s = with_xy(base[0], frame.from_gym(s_gym))
        g = with_xy(base[1], frame.from_gym(g_gym))
        v = np.asarray(value_fn(s, g))
        d = grid.distance(s_gym, g_gym)
        return v, d

    v, d = pairs(sample_free_xy(grid, num_pairs, rng))
    out = {"spearman_all": spearman(v, -d), "num_pairs": num_pairs}
    if removed is not None:
        goal_gym = frame.to_gym(np.asarray(removed["goal"], np.float64))
        v_r, d_r = pairs(sample_xy_near(grid, goal_gym, removed["radius"], num_pairs, rng))
        out["spearman_removed"] = spearman(v_r, -d_r)
        out["removed_region"] = {"goal": list(map(float, removed["goal"])), "radius": float(removed["radius"])}
    out.update(greedy_ascent_metrics(value_fn, states, frame, seed=seed))
    return out


def at_rest(base_state: np.ndarray) -> np.ndarray:
    """A dataset state standing still: PointMaze states are (x, y, vx, vy), so the velocity is zeroed;
    any other state (AntMaze's joints) is kept as it is, only its xy is ever replaced."""
    s = np.array(base_state, dtype=np.float32, copy=True)
    if s.shape[-1] == 4:
        s[..., 2:] = 0.0
    return s


def cell_values(value_fn, base_state: np.ndarray, frame: MazeFrame, goal_cells: np.ndarray) -> np.ndarray:
    """V(c, g) for every free cell c (rows, in `grid.free_cells` order) and goal cell g (columns), both at
    their cell centres and at rest (`at_rest`)."""
    grid = frame.grid
    cells = grid.free_cells
    rest = at_rest(base_state)
    s = with_xy(np.repeat(rest[None], len(cells), 0), frame.from_gym(grid.cell_to_xy(cells)))
    out = np.empty((len(cells), len(goal_cells)), np.float64)
    for j, g in enumerate(np.asarray(goal_cells)):
        goal = with_xy(rest[None], frame.from_gym(grid.cell_to_xy(g)[None]))
        out[:, j] = np.asarray(value_fn(s, np.repeat(goal, len(cells), 0)), np.float64).reshape(-1)
    return out


def greedy_ascent(grid: MazeGrid, v: np.ndarray) -> np.ndarray:
    """Where greedy ascent of `v` (one value per free cell) over the cell graph ends, from every free cell:
    move to the 4-neighbour with the highest value while it is higher than here. (F,) free-cell ids."""
    ids = grid._cell_id
    h, w = grid.shape
    nbrs = []
    for i, j in grid.free_cells:
        nbrs.append([ids[a, b] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                     if 0 <= a < h and 0 <= b < w and ids[a, b] >= 0])
    step = np.arange(len(v))
    for c, nb in enumerate(nbrs):
        if nb:
            best = max(nb, key=lambda n: v[n])
            if v[best] > v[c]:
                step[c] = best
    end = step.copy()
    for _ in range(len(v)):  # strictly increasing values: no cycles, at most F moves
        nxt = step[end]
        if np.array_equal(nxt, end):
            break
        end = nxt
    return end


def greedy_ascent_metrics(value_fn, states: np.ndarray, frame: MazeFrame, goal_cell: np.ndarray | None = None,
                          random_goals: int = 20, seed: int = 0) -> dict:
    """Whether an agent that climbs V(., g) reaches g: the fraction of free cells from which greedy ascent of
    V over the cell graph ends at the goal cell, for the evaluation goal (the paper's, `goal_cell`) and for
    `random_goals` random goal cells, and the false peaks (local maxima other than the goal) of the evaluation
    goal's V, as (row, col) cells. Cells and goals at their centres, at rest (`cell_values`)."""
    grid = frame.grid
    goal_cell = np.asarray(grid.eval_goal_cell if goal_cell is None else goal_cell)
    rng = np.random.default_rng(seed)
    base = states[rng.integers(len(states))]
    others = grid.free_cells[rng.choice(len(grid.free_cells), size=min(random_goals, len(grid.free_cells)),
                                        replace=False)]
    V = cell_values(value_fn, base, frame, np.concatenate([goal_cell[None], others]))
    ids = grid._cell_id
    reached = []
    for j, g in enumerate(np.concatenate([goal_cell[None], others])):
        end = greedy_ascent(grid, V[:, j])
        reached.append(float(np.mean(end == ids[g[0], g[1]])))
    end = greedy_ascent(grid, V[:, 0])
    peaks = sorted({int(e) for e in end} - {int(ids[goal_cell[0], goal_cell[1]])})
    return {"greedy_eval_goal": reached[0], "greedy_random_goals": float(np.mean(reached[1:])) if others.size else None,
            "false_peaks": [[int(x) for x in grid.free_cells[p]] for p in peaks],
            "greedy_cells": int(len(grid.free_cells)), "greedy_random_goal_count": int(len(others))}


def heatmap_arrays(value_fn, states: np.ndarray, frame: MazeFrame, goal_xy: np.ndarray, per_cell: int = 8,
                   seed: int = 0):
    """V(s, g) and the true distance on a regular xy grid (NaN inside walls), gymnasium frame."""
    grid = frame.grid
    h, w = grid.shape
    s = grid.cell_size
    xmin, _, _, ymax = grid.xy_bounds
    xs = xmin + (np.arange(w * per_cell) + 0.5) * s / per_cell
    ys = ymax - (np.arange(h * per_cell) + 0.5) * s / per_cell
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X.ravel(), Y.ravel()], 1)
    cells = grid.xy_to_cell(pts)
    free = ~grid.walls[cells[:, 0], cells[:, 1]]
    rng = np.random.default_rng(seed)
    base = states[rng.integers(len(states))]
    goal_state = with_xy(base[None], np.asarray(goal_xy, np.float32)[None])
    s_states = with_xy(np.repeat(base[None], free.sum(), 0), frame.from_gym(pts[free]))
    V = np.full(len(pts), np.nan)
    V[free] = np.asarray(value_fn(s_states, np.repeat(goal_state, free.sum(), 0)))
    D = np.full(len(pts), np.nan)
    D[free] = grid.distance(pts[free], np.repeat(frame.to_gym(np.asarray(goal_xy))[None], free.sum(), 0))
    return V.reshape(X.shape), D.reshape(X.shape), (xs[0], xs[-1], ys[-1], ys[0])


def plot_heatmap(path, V, D, extent, goal_gym, removed_gym=None, title=""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, img, name in ((axes[0], V, "V(s, g)"), (axes[1], -D, "minus true distance (BFS)")):
        im = ax.imshow(img, extent=extent, origin="upper", cmap="viridis")
        ax.plot(*goal_gym, marker="*", color="red", markersize=14)
        if removed_gym is not None:
            ax.add_patch(plt.Circle(removed_gym[0], removed_gym[1], fill=False, color="red", ls="--"))
        ax.set_title(name)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def episode_curves(value_fn, obs: np.ndarray) -> dict:
    """V(s_t, g) for goals at the start, middle and end of one episode, and rank correlations.

    For a goal at step k the correlation is with -|t - k| (fewer steps to the goal, higher value);
    `spearman_time` is the one for the last frame, where it is simply the correlation with t.
    """
    T = len(obs)
    out = {"length": T, "curves": {}, "spearman": {}}
    for name, k in (("start", 0), ("middle", T // 2), ("end", T - 1)):
        g = np.repeat(obs[k:k + 1], T, 0)
        v = np.asarray(value_fn(obs, g), np.float64)
        out["curves"][name] = {"goal_index": int(k), "values": v.tolist()}
        out["spearman"][name] = spearman(v, -np.abs(np.arange(T) - k))
    out["spearman_time"] = value_order_correlation(out["curves"]["end"]["values"])  # = spearman["end"]
    return out


def plot_curves(path, curves: dict, title=""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, c in curves["curves"].items():
        ax.plot(c["values"], label=f"goal = {name} (t={c['goal_index']}), rho={curves['spearman'][name]:.2f}")
        ax.axvline(c["goal_index"], color="gray", lw=0.5)
    ax.set_xlabel("t")
    ax.set_ylabel("V(s_t, g)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def default_goal(extra: dict, frame: MazeFrame) -> np.ndarray:
    corr = extra.get("corruption")
    if corr:
        return np.asarray(corr["goal"], np.float64)
    if "eval_goal" in extra:
        return np.asarray(extra["eval_goal"], np.float64)
    return frame.from_gym(eval_goal_xy(frame.grid))


# ----------------------------------------------------------------------------- report card
def value_order_correlation(values) -> float:
    """VOC, as OpenGVL and Robometer report it: Spearman's rank correlation between the predicted
    progress (here a value or reward) along one episode and the frame order, in [-1, 1]. It is the
    `spearman_time` of `episode_curves` (the goal at the episode's end) for any per-frame score;
    0 for an episode whose score does not vary (or is one frame long)."""
    v = np.asarray(values, np.float64).reshape(-1)
    return spearman(v, np.arange(len(v))) if len(v) > 1 and np.ptp(v) > 0 else 0.0


def auroc(scores, labels) -> float:
    """Area under the ROC curve of `scores` separating `labels` True (success) from False: the
    probability that a random success scores higher than a random failure, ties counting one half
    (the Mann-Whitney U statistic divided by n_success * n_failure). NaN without both classes."""
    s = np.asarray(scores, np.float64).reshape(-1)
    y = np.asarray(labels, bool).reshape(-1)
    if len(s) != len(y):
        raise ValueError(f"auroc: {len(s)} scores for {len(y)} labels")
    pos, neg = s[y], s[~y]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(pos) * len(neg)))


def roc_curve_points(scores, labels) -> tuple[np.ndarray, np.ndarray]:
    """(false positive rate, true positive rate) at every threshold, from (0, 0) to (1, 1)."""
    s = np.asarray(scores, np.float64).reshape(-1)
    y = np.asarray(labels, bool).reshape(-1)
    thresholds = np.concatenate([[np.inf], np.unique(s)[::-1]])
    tpr = np.array([(s[y] >= t).mean() if y.any() else 0.0 for t in thresholds])
    fpr = np.array([(s[~y] >= t).mean() if (~y).any() else 0.0 for t in thresholds])
    return fpr, tpr


def plot_report_card(path, episodes: dict, auc: float, title: str = "", score_name: str = "score"):
    """The report card's figure: the score along each episode over normalised time (successes
    green, failures red), and the ROC curve of the end-of-episode score.
    `episodes`: {episode: {"scores": [...], "success": bool, "voc": float}}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_roc) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.6, 1]})
    for label, color, name in ((True, "tab:green", "success"), (False, "tab:red", "failure")):
        shown = False
        for ep in episodes.values():
            if ep["success"] is not label:
                continue
            v = np.asarray(ep["scores"], np.float64)
            t = np.linspace(0.0, 1.0, len(v)) if len(v) > 1 else np.zeros(1)
            ax.plot(t, v, color=color, alpha=0.6, lw=1, label=None if shown else name)
            shown = True
    vocs = [ep["voc"] for ep in episodes.values()]
    ax.set_xlabel("episode time (0 = first frame, 1 = last)")
    ax.set_ylabel(score_name)
    ax.set_title(f"{len(episodes)} episodes, mean VOC {np.mean(vocs):.2f}" if vocs else "no episodes")
    ax.legend(fontsize=8)
    labels = [ep["success"] for ep in episodes.values()]
    if any(labels) and not all(labels):
        fpr, tpr = roc_curve_points([ep["scores"][-1] for ep in episodes.values()], labels)
        ax_roc.plot(fpr, tpr, color="tab:blue", drawstyle="steps-post")
        ax_roc.set_title(f"end-of-episode {score_name}: AUROC {auc:.2f}")
    else:
        ax_roc.set_title("AUROC needs successes and failures")
    ax_roc.plot([0, 1], [0, 1], color="gray", lw=0.5, ls="--")
    ax_roc.set_xlabel("false positive rate")
    ax_roc.set_ylabel("true positive rate")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
