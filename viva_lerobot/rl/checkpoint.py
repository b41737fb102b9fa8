"""A run's checkpoint, `<output_dir>/checkpoint/`: the agent, the replay buffer, torch's RNG and the loop's
state (state.json), written atomically; `--resume=true` reads it back."""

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


def save_checkpoint(out: Path, agent: SACRLPD, replay: ReplayBuffer, state: dict) -> None:
    tmp = out / f".checkpoint.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save({"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}, tmp / "agent.pt")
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
    try:
        blob = torch.load(ck / "agent.pt", weights_only=True, map_location=device)
        agent = SACRLPD.from_state_dict(blob["agent"], device=device)
        with np.load(ck / "replay.npz", allow_pickle=False) as z:
            replay.load_state_arrays(z)
        state = json.loads((ck / "state.json").read_text())
    except Exception as e:  # a damaged checkpoint: say which, do not start over silently
        raise VivaError(f"{ck}: cannot resume from this checkpoint ({type(e).__name__}: "
                        f"{' '.join(str(e).split())[:200]}); delete it to start the run over") from e
    torch.set_rng_state(blob["torch_rng"])
    return agent, state
