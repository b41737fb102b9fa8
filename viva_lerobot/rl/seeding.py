"""The one place that turns a run's `--seed` into the seeds of everything random in it.

Each random part of a `viva-rl` run draws from a stream of its own, all derived from `--seed` by numpy's
`SeedSequence` (so two parts never share a stream and two runs that differ in `--seed` differ in every
part), unless the part's own seed is given on the command line (`--agent.seed`). The streams:

- `agent`: the agent's initial weights and its noise generator (action noise, the critic subsets, DrQ's shifts);
- `env`: the training env's reset seeds, the warm-up actions and JSRL's curriculum draws;
- `replay`: which online transitions each update samples;
- `prior`: which prior transitions each update samples (viva, rlpd, jsrl, vptr);
- `guide`: JSRL's behaviour-cloned guide (its weights and minibatches);
- `torch`: torch's global generator (anything not given a generator of its own).

DreamerV2 runs sheeprl, which seeds itself from `--seed`. The evaluation episodes are seeded by the env step
alone (10_000 + step, rl/evaluation.py), the same for every seed on purpose: the seeds' evaluations then differ
only by the agents.

`SEEDING_VERSION` goes into every run's metrics.json; viva-sweep names a table that mixes versions. Version 1,
the runs made before this module, had no such record: their agents were seeded by `agent.seed`, which defaulted
to 0 and which no recipe set, so every seed of a table started from the SAME initial weights and action noise;
only env resets, warm-up actions and replay sampling depended on `--seed` (and those three shared one integer).
"""

from __future__ import annotations

import numpy as np

from viva_lerobot.errors import VivaError

SEEDING_VERSION = 2
STREAMS = ("agent", "env", "replay", "prior", "guide", "torch")
SEED_MAX = 2**32 - 1  # numpy's and torch's generators both take any seed in [0, 2**32)


def check_seed(seed, field: str = "--seed") -> int:
    """A seed a user gave: an integer in [0, 2**32), else one line."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= SEED_MAX:
        raise VivaError(f"{field} must be an integer from 0 to {SEED_MAX}, got {seed!r}")
    return int(seed)


def derive(seed: int, stream: str) -> int:
    """The seed of one stream of a run seeded `seed` (a 32-bit integer; distinct streams are independent)."""
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r}; one of {STREAMS}")
    ss = np.random.SeedSequence(check_seed(seed), spawn_key=(STREAMS.index(stream),))
    return int(ss.generate_state(1, np.uint32)[0])


def run_seeds(seed: int, agent_seed: int | None = None) -> dict[str, int]:
    """Every stream's seed for a run seeded `seed`; `agent_seed` (`--agent.seed`), where given, is the agent's."""
    seeds = {"run": check_seed(seed), **{s: derive(seed, s) for s in STREAMS}}
    if agent_seed is not None:
        seeds["agent"] = check_seed(agent_seed, "--agent.seed")
    return seeds
