"""The last two figures of docs/lerobot.md's gym-hil example (results/gym_hil_pick/): lerobot's RA-BC weights over the
progress file, split by the episodes' success labels, and the relabelled dataset read by lerobot's learner's buffer.

    python benchmarks/gym_hil_example_checks.py --train=data/gym_hil_pick_splits/train \
        --progress=runs/progress/sarm_progress.parquet --relabelled=data/gym_hil_pick_viva

Prints one JSON object. The RA-BC weighting is lerobot's own (`make_sample_weighter`, with an ACT config's chunk of
4 as in tests/test_progress.py); success is `next.reward` > 0 at any frame (viva_lerobot.data.labels' rule).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from torch.utils.data import DataLoader


def main(argv: list[str] | None = None) -> None:
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.rl.buffer import ReplayBuffer
    from lerobot.utils.sample_weighting import SampleWeightingConfig, make_sample_weighter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True)
    ap.add_argument("--progress", required=True)
    ap.add_argument("--relabelled", required=True)
    args = ap.parse_args(argv)

    ds = LeRobotDataset("local/train", root=args.train)
    hf = ds.hf_dataset.with_format("numpy")
    episode, reward = np.asarray(hf["episode_index"]), np.asarray(hf["next.reward"]).reshape(-1)
    succeeded = {int(e): bool(reward[episode == e].max() > 0) for e in np.unique(episode)}
    frame_success = np.array([succeeded[int(e)] for e in episode])
    out: dict = {"episodes": {"success": sum(succeeded.values()), "failure": len(succeeded) - sum(succeeded.values())},
                 "frames": len(ds)}

    policy = type("Policy", (), {"config": ACTConfig(chunk_size=4, n_action_steps=4)})()
    batch = next(iter(DataLoader(ds, batch_size=len(ds), shuffle=False)))
    s = np.array([succeeded[int(e)] for e in batch["episode_index"].numpy()])
    for head in ("sparse", "dense"):
        weighter = make_sample_weighter(SampleWeightingConfig(type="rabc", progress_path=args.progress, head_mode=head),
                                        policy, torch.device("cpu"))
        w = weighter.compute_batch_weights(batch)[0].numpy()
        out[f"rabc_{head}"] = {"mean_weight_success_frames": float(w[s].mean()),
                               "mean_weight_failure_frames": float(w[~s].mean()),
                               "zero_weight_share_success": float((w[s] == 0).mean()),
                               "zero_weight_share_failure": float((w[~s] == 0).mean())}

    rl = LeRobotDataset("local/relabelled", root=args.relabelled)
    new_reward = np.asarray(rl.hf_dataset.with_format("numpy")["next.reward"]).reshape(-1)
    keys = [k for k in rl.meta.features if k.startswith("observation.")]
    buffer = ReplayBuffer.from_lerobot_dataset(rl, device="cpu", state_keys=keys, optimize_memory=True)
    returns = {e: float(new_reward[episode == e].sum()) for e in succeeded}
    out["relabelled"] = {
        "transitions": len(buffer), "buffer_state_keys": keys,
        "buffer_rewards_equal_dataset": bool(np.allclose(buffer.rewards[:len(rl)].numpy(), new_reward, rtol=1e-6)),
        "mean_reward_success_frames": float(new_reward[frame_success].mean()),
        "mean_reward_failure_frames": float(new_reward[~frame_success].mean()),
        "mean_return_success": float(np.mean([r for e, r in returns.items() if succeeded[e]])),
        "mean_return_failure": float(np.mean([r for e, r in returns.items() if not succeeded[e]])),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
