"""`viva-train`: learn an ICVF value from one or more LeRobot datasets.

    viva-train --config_path=recipes/icvf_pointmaze_corrupt.yaml --dataset.root=R --output_dir=DIR
    accelerate launch -m viva_lerobot.scripts.train --config_path=... (multi-GPU, same flags)

Any field of TrainConfig can be overridden (`--steps=2000`, `--model.type=multilinear`).
The trained value is written to DIR/final/ (ICVFValue.from_pretrained(DIR/final)); a
non-finite loss or a bad setting exits non-zero with a one-line error.
"""

from __future__ import annotations

from viva_lerobot.icvf.config import TrainConfig
from viva_lerobot.icvf.trainer import train
from viva_lerobot.scripts import cli


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-train", TrainConfig, train, argv)


if __name__ == "__main__":
    main()
