"""A run's checkpoint, `<output_dir>/checkpoint/`: the agent with its optimisers and torch's RNG
(agent.safetensors + agent.json, a tensor tree: no pickle), the replay buffer (replay.npz, numeric arrays
read without pickle) and the loop's state (state.json), written atomically; `--resume=true` reads it back."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.agent import SACRLPD
from viva_lerobot.rl.replay import ReplayBuffer
from viva_lerobot.tensor_tree import load_tree, save_tree, tree_files

AGENT_STEM = "agent"  # agent.safetensors + agent.json


def save_checkpoint(out: Path, agent: SACRLPD, replay: ReplayBuffer, state: dict) -> None:
    tmp = out / f".checkpoint.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_tree({"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}, tmp / AGENT_STEM)
    np.savez(tmp / "replay.npz", **replay.state_arrays())
    (tmp / "state.json").write_text(json.dumps(state))
    final = out / "checkpoint"
    old = out / f".checkpoint.old-{os.getpid()}"
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def load_checkpoint(out: Path, replay: ReplayBuffer, device: str):
    ck = out / "checkpoint"
    if (ck / "agent.pt").exists() and not tree_files(ck / AGENT_STEM)[1].exists():
        raise VivaError(f"{ck}: written by an earlier viva-lerobot (agent.pt, a torch pickle, which this version "
                        "does not load); resume it with that version, or delete the folder to start the run over")
    try:
        blob = load_tree(ck / AGENT_STEM)  # on the CPU: RNG states must be; the agent moves its own parts
        agent = SACRLPD.from_state_dict(blob["agent"], device=device)
        with np.load(ck / "replay.npz", allow_pickle=False) as z:
            replay.load_state_arrays(z)
        state = json.loads((ck / "state.json").read_text())
    except VivaError as e:  # a tensor-tree file that is missing or damaged: the message names it
        raise VivaError(f"{ck}: cannot resume from this checkpoint ({e}); delete it to start the run over") from e
    except Exception as e:  # a damaged checkpoint: say which, do not start over silently
        raise VivaError(f"{ck}: cannot resume from this checkpoint ({type(e).__name__}: "
                        f"{' '.join(str(e).split())[:200]}); delete it to start the run over") from e
    torch.set_rng_state(blob["torch_rng"])
    return agent, state
