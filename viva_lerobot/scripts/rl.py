"""`viva-rl`: one online RL run (see viva_lerobot/rl/runner.py).

    viva-rl --config_path=recipes/rl_pointmaze_corrupt.yaml --method=viva --seed=0 --output_dir=DIR
"""

from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.runner import run
from viva_lerobot.scripts import cli


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-rl", RLConfig, run, argv)


if __name__ == "__main__":
    main()
