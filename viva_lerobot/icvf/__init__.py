"""ICVF value learning: V(s, s+, z) from action-free trajectories, frozen as V(s, g) for RL.

- config.py   dataclass configs (draccus): model/encoder choices, the ICVF settings, TrainConfig
- encoders.py e(.) shared by s, s+ and z: identity, MLP, IMPALA, ResNet-v2-26, D4PG CNN
- model.py    ICVFValue: monolithic / multilinear heads, batched; value(s, g); hub save/load
- sampler.py  the (s, s', s+, z) index sampler with the goal mixture, rewards and masks
- loss.py     the ICVF loss and the Polyak target update
- trainer.py  the accelerate training loop (`viva-train`), with its parts:
  data.py (the frames it reads), augment.py (the crop), batches.py (the batch stream),
  checkpoint.py (checkpoints and the final value), evaluation.py (in-training diagnostics),
  tracking.py (tracker names, the loss log)
"""

from viva_lerobot.icvf.config import (
    ICVFConfig,
    ICVFModelConfig,
    MonolithicConfig,
    MultilinearConfig,
    TrainConfig,
)
from viva_lerobot.icvf.loss import icvf_loss, polyak_update
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.icvf.sampler import ICVFSampler

__all__ = [
    "ICVFConfig",
    "ICVFModelConfig",
    "ICVFSampler",
    "ICVFValue",
    "MonolithicConfig",
    "MultilinearConfig",
    "TrainConfig",
    "icvf_loss",
    "polyak_update",
]
