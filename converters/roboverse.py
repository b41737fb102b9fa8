"""`--source.type=roboverse`: COG-style datasets generated on the RoboVerse port with its scripted policies.

What RoboVerse's scripted_collect.py does, on this toolkit's port (`viva_lerobot.envs.roboverse`):
attempts of a scripted policy with N(0, noise) action noise (clipped to +-0.9), each up to
`steps` steps or until the policy is done; an attempt is kept when its accept flag holds at its
last step, or always with `keep_failures` (scripted_collect's `--save-all`), until `episodes`
are kept. Each kept attempt is written exactly as `--source.type=cog` writes a trajectory of a
saved file (`viva_lerobot.converters.cog.trajectory_episode`: T + 1 frames, the same features), so generated
and downloaded COG data mix in one training run.

    viva-convert --source.type=roboverse --source.dataset=pickplace_prior --source.scale=0.05 --dataset.root=R
    viva-convert --source.type=roboverse --source.env=Widow250PickTray-v0 --source.policy=pickplace \\
        --source.episodes=200 --source.accept_key=place_success_target --dataset.root=R

`--source.dataset` takes a COG file's settings (`viva_lerobot.converters.cog.COG_DATASETS`: env, policy, accept
key, steps, size, task); any field given on the command line overrides it, and `--source.scale`
multiplies the size (the recipes `recipes/data_cog_*.yaml` use a fraction of the paper's sizes that
generates in minutes on a CPU). Attempts run in worker processes, `shard_episodes` kept
attempts per shard, each shard with its own seed (`seed`, shard index), written as a dataset of
its own and reused by a rerun after an interruption (`viva_lerobot.data.episodes.ShardedEpisodes`).
The card records attempts, successes and the success rate.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass

import numpy as np

from viva_lerobot import __version__
from viva_lerobot.converters.base import Conversion, SourceConfig
from viva_lerobot.converters.cog import (
    COG_DATASETS,
    COG_FPS,
    ROBOT_TYPE,
    CogSchema,
    cog_features,
    trajectory_episode,
)
from viva_lerobot.data.episodes import Episode, Provenance, Shard, ShardedEpisodes, shard_name
from viva_lerobot.distributed import available_cores
from viva_lerobot.errors import VivaError

# A shard that keeps only successes gives up after this many attempts per wanted trajectory.
MAX_ATTEMPTS_PER_KEPT = 50


@dataclass(frozen=True)
class Generation:
    """The resolved settings of a generation (what decides the data), picklable for the workers."""

    env: str
    policy: str
    accept_key: str
    steps: int
    noise: float
    keep_failures: bool
    task: str
    seed: int


@SourceConfig.register_subclass("roboverse")
@dataclass
class RoboverseSource(SourceConfig):
    dataset: str | None = None  # a COG file's settings (viva_lerobot.converters.cog.COG_DATASETS), e.g. pickplace_prior
    env: str | None = None  # a viva_lerobot.envs.roboverse id, e.g. Widow250PickTray-v0
    policy: str | None = None  # a scripted policy (viva_lerobot.envs.roboverse.policies.POLICIES)
    episodes: int | None = None  # trajectories to keep (scripted_collect -n), before `scale`
    scale: float = 1.0  # multiplies `episodes` (the recipes: a fraction of the paper's sizes)
    steps: int | None = None  # steps per attempt (scripted_collect -t); default: the dataset's or the env's horizon
    noise: float = 0.1  # std of the Gaussian action noise (RoboVerse's convention; then clipped to +-0.9)
    accept_key: str | None = None  # the info flag of a successful attempt; also next.success
    keep_failures: bool | None = None  # keep failed attempts too (scripted_collect --save-all); default true
    task: str | None = None  # the dataset's task; default: the COG dataset's or the env's description
    seed: int = 0
    num_workers: int | None = None  # worker processes; default: the cores this process may use
    shard_episodes: int = 20  # kept trajectories per shard (the unit a rerun reuses)
    max_shards_per_run: int | None = None  # write at most this many new shards, then stop (rerun to go on)
    video: bool = False  # store frames as AV1 video instead of PNG images

    def resolve(self) -> tuple[Generation, int]:
        from viva_lerobot.envs.roboverse import ENV_IDS, task_of
        from viva_lerobot.envs.roboverse.policies import POLICIES

        d = None
        if self.dataset is not None:
            if self.dataset not in COG_DATASETS:
                raise VivaError(f"--source.dataset: unknown COG dataset {self.dataset!r}; known: {sorted(COG_DATASETS)}")
            d = COG_DATASETS[self.dataset]
        env = self.env or (d.env if d else None)
        policy = self.policy or (d.policy if d else None)
        if env is None or policy is None:
            raise VivaError("set --source.dataset (a COG dataset) or both --source.env and --source.policy")
        bare = env.split("/", 1)[-1]
        if bare not in ENV_IDS:
            raise VivaError(f"--source.env: {env!r} is not a RoboVerse id of the port; known: {sorted(ENV_IDS)}")
        if policy not in POLICIES:
            raise VivaError(f"--source.policy: unknown scripted policy {policy!r}; known: {sorted(POLICIES)}")
        task = task_of(bare)
        episodes = self.episodes if self.episodes is not None else (d.trajectories if d else None)
        if episodes is None:
            raise VivaError("--source.episodes is required without --source.dataset")
        if episodes <= 0 or not 0 < self.scale < math.inf:  # NaN fails both comparisons
            raise VivaError(f"--source.episodes ({episodes}) and --source.scale ({self.scale}) must be positive")
        n = max(1, round(episodes * self.scale))
        if self.steps is not None and self.steps <= 0:
            raise VivaError(f"--source.steps must be positive, got {self.steps} (leave it out for the default)")
        steps = self.steps or (d.steps if d else task.horizon)
        if steps <= 0 or not 0 <= self.noise < math.inf or self.shard_episodes <= 0:
            raise VivaError("--source.steps and --source.shard_episodes must be positive, --source.noise >= 0")
        keep = self.keep_failures if self.keep_failures is not None else (d.keep_failures if d else True)
        gen = Generation(env=bare, policy=policy, accept_key=self.accept_key or (d.accept_key if d else task.success_key),
                         steps=int(steps), noise=float(self.noise), keep_failures=bool(keep),
                         task=self.task or (d.task if d else task.description), seed=int(self.seed))
        return gen, n

    def read(self) -> Conversion:
        gen, n = self.resolve()
        schema = env_schema(gen.env)
        if gen.accept_key not in schema.info_dtypes:
            raise VivaError(f"--source.accept_key: {gen.accept_key!r} is not an info flag of {gen.env}; "
                            f"it has {sorted(schema.info_dtypes)}")
        counts = [self.shard_episodes] * (n // self.shard_episodes)
        if n % self.shard_episodes:
            counts.append(n % self.shard_episodes)
        shards = []
        for i, count in enumerate(counts):
            identity = {"version": __version__, "generation": asdict(gen), "shard": i, "count": count}
            shards.append(Shard(name=shard_name(i, identity), read=GenerationShard(gen, i, count, schema)))
        prov = Provenance(converter="roboverse", source_files=[f"generated:viva/{gen.env}"])
        prov.extra["roboverse"] = {**asdict(gen), "dataset": self.dataset, "episodes": n, "scale": self.scale,
                                   "simulator": "viva_lerobot.envs.roboverse (a port of RoboVerse a443f79)"}
        workers = self.num_workers or available_cores()
        return Conversion(episodes=ShardedEpisodes(shards, num_workers=workers,
                                                   max_shards_per_run=self.max_shards_per_run),
                          features=cog_features(schema, self.video), fps=COG_FPS, provenance=prov,
                          robot_type=ROBOT_TYPE, total=n)


def env_schema(env_id: str) -> CogSchema:
    """The COG schema of an env's trajectories: its state and action sizes and its info flags."""
    import gymnasium as gym

    import viva_lerobot.envs.roboverse as rv

    env = gym.make(rv.full_id(env_id))
    try:
        obs, info = env.reset(seed=0)
    finally:
        env.close()
    flags = {k: ("bool" if isinstance(v, bool) else "float32") for k, v in info.items() if k != "success"}
    return CogSchema(state_dim=len(obs["state"]), action_dim=env.action_space.shape[0],
                     obs_extras=("object_position", "object_orientation"), info_dtypes=flags)


@dataclass
class GenerationShard:
    """`Shard.read`: `count` kept attempts, generated in a worker process from seed (gen.seed, index)."""

    gen: Generation
    index: int
    count: int
    schema: CogSchema

    def __call__(self, prov: Provenance) -> Iterator[Episode]:
        import gymnasium as gym

        import viva_lerobot.envs.roboverse as rv
        from viva_lerobot.envs.roboverse.collect import collect_trajectory
        from viva_lerobot.envs.roboverse.policies import make_policy

        g = self.gen
        rng = np.random.default_rng([g.seed, self.index])
        env = gym.make(rv.full_id(g.env))
        policy = make_policy(g.policy, env, rng)
        counts = prov.extra.setdefault("counts", {})
        attempts = successes = kept = 0
        where = f"generated:viva/{g.env} shard {self.index}"
        try:
            while kept < self.count:
                if not g.keep_failures and attempts >= MAX_ATTEMPTS_PER_KEPT * self.count:
                    raise VivaError(f"{where}: {successes} successes in {attempts} attempts of {g.policy} "
                                    f"({g.accept_key}); too few to keep only successes (set keep_failures)")
                traj, ok = collect_trajectory(env, policy, g.steps, g.noise, g.accept_key, rng,
                                              seed=int(rng.integers(2**31)))
                attempts += 1
                successes += ok
                if ok or g.keep_failures:
                    yield trajectory_episode(traj, kept, where, self.schema, g.accept_key, g.task)
                    kept += 1
        finally:
            env.close()
            for k, v in (("attempts", attempts), ("successes", successes), ("kept", kept)):
                counts[k] = counts.get(k, 0) + v
