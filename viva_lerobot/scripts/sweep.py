"""`viva-sweep`: methods x seeds of an RL recipe and the results table (see viva_lerobot/rl/sweep.py)."""

from viva_lerobot.rl.sweep import SweepConfig, sweep
from viva_lerobot.scripts import cli


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-sweep", SweepConfig, sweep, argv)


if __name__ == "__main__":
    main()
