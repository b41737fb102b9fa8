r"""`viva-hilserl`: lerobot 0.6.1's own RL programs with the ViVa reward in their env pipeline.

    viva-hilserl actor --config_path=train_config.json \
        --value.path=outputs/icvf/run/final --viva_reward.goal_image=goal.png \
        --viva_reward.beta=0.5 --viva_reward.reward_form=potential --viva_reward.gamma=0.99
    viva-hilserl gym_manipulator --config_path=env_config.json --mode=record --value.path=...
    viva-hilserl gym_manipulator --env.name=gym_hil --env.task=PandaPickCubeScripted-v0 --mode=record ...

The first word picks lerobot's program: `actor` (`python -m lerobot.rl.actor`) or `gym_manipulator`
(`python -m lerobot.rl.gym_manipulator`: record or replay episodes; recorded `next.reward` is then
the ViVa reward). Without `--value.path` and `--viva_reward.*` lerobot's program runs unchanged, with the
env's own reward; either way the toolkit's envs are registered first, among them
`gym_hil/PandaPickCubeScripted-v0`, gym-hil's pick-cube with a scripted operator for the recorder
(viva_lerobot/envs/gym_hil_operator.py). `--value.path` is the value (viva-train's `<output_dir>/final`: the step's
`value_path`). Every `--viva_reward.<setting>` (the fields of
`viva_lerobot.rewards.reward_step.VivaRewardStepConfig`; `--viva_reward.config_path=FILE` reads
them from a YAML / JSON file) sets the ViVa reward step; every other argument goes to lerobot's
program unchanged. The learner needs nothing: it trains on the rewards the actor sends (run
`python -m lerobot.rl.learner` as usual; give it an offline dataset relabelled by `viva-relabel`
with the same settings, so both halves of its batches carry the same reward). Why a wrapper:
lerobot 0.6.1's env config has no field for an extra processor step (see
`viva_lerobot.rewards.lerobot_rl`).
"""

from __future__ import annotations

import gc
import sys

from viva_lerobot.errors import VivaError
from viva_lerobot.scripts import cli

PREFIX = "--viva_reward."
VALUE_FLAG = "--value.path"  # the step's value_path, named as every command names a value
EPISODE_LOG_FLAG = "--episode_log"  # ours: one JSON line per episode (rewards.lerobot_rl.EpisodeLog)
PROGRAMS = ("actor", "gym_manipulator")
NAME = "viva-hilserl"


def split_episode_log(argv: list[str]) -> tuple[str | None, list[str]]:
    """(the `--episode_log` file or None, the other arguments)."""
    path, rest = None, []
    i = 0
    while i < len(argv):
        name, eq, val = argv[i].partition("=")
        if name == EPISODE_LOG_FLAG:
            if not eq:
                if i + 1 >= len(argv) or argv[i + 1].startswith("--"):
                    cli._fail(NAME, f"{EPISODE_LOG_FLAG} needs a file: {EPISODE_LOG_FLAG}=episodes.jsonl")
                val, i = argv[i + 1], i + 1
            if not val:
                cli._fail(NAME, f"{EPISODE_LOG_FLAG} needs a file: {EPISODE_LOG_FLAG}=episodes.jsonl")
            path = val
        else:
            rest.append(argv[i])
        i += 1
    return path, rest


def split_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the ViVa step's flags without their prefix, lerobot's arguments); `--value.path` is the step's
    `--value_path`."""
    ours, theirs = [], []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg.split("=", 1)[0] == VALUE_FLAG:
            arg = f"{PREFIX}value_path" + arg[len(VALUE_FLAG):]
        if arg.startswith(PREFIX):
            flag = "--" + arg[len(PREFIX):]
            if "=" not in arg and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
                ours += [flag, argv[i + 1]]
                i += 2
                continue
            ours.append(flag)
        else:
            theirs.append(arg)
        i += 1
    return ours, theirs


def parse_viva(args: list[str]):
    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig
    from viva_lerobot.rl.reward import check_reward_form

    viva = cli.parse(NAME, VivaRewardStepConfig, args)
    try:
        check_reward_form(viva.reward_form, viva.value_of)
        if viva.value_path is None and viva.pretrained_path is None:
            if not args:  # no ViVa settings at all: lerobot's program as it is, with the env's own reward
                return None
            raise VivaError(f"the {PREFIX}<setting> flags need {VALUE_FLAG}=<viva-train output_dir>/final (or "
                            f"{PREFIX}pretrained_path= a saved viva_icvf reward model)")
        viva.reward_model_config().check()  # the goal options, before lerobot starts anything
    except VivaError as e:
        cli._fail(NAME, str(e))
    return viva


def usage() -> str:
    import dataclasses

    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig

    settings = "\n".join(f"  {VALUE_FLAG if f.name == 'value_path' else PREFIX + f.name}  (default: {f.default!r})"
                         for f in dataclasses.fields(VivaRewardStepConfig))
    return (f"usage: {NAME} {{{','.join(PROGRAMS)}}} [{VALUE_FLAG}=VALUE] [{PREFIX}<setting>=VALUE ...] "
            f"[{EPISODE_LOG_FLAG}=FILE] "
            "[lerobot's arguments ...]\n"
            f"{__doc__}\nThe step's settings:\n{settings}\n\n"
            f"`{NAME} actor --help` prints lerobot's own help for its arguments.")


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        raise SystemExit(0)  # as argparse and draccus end --help
    program, rest = argv[0], argv[1:]
    if program not in PROGRAMS:
        cli._fail(NAME, f"the first argument names lerobot's program, one of {', '.join(PROGRAMS)}; got {program!r}")
    episode_log, rest = split_episode_log(rest)
    ours, theirs = split_args(rest)
    viva = parse_viva(ours)

    import viva_lerobot.envs  # registers gym_hil/PandaPickCubeScripted-v0
    import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf and the viva_reward step)
    from viva_lerobot.rewards.lerobot_rl import patch_episode_log, patch_lerobot_rl

    if viva is None:
        print(f"{NAME}: no {VALUE_FLAG}: lerobot's {program} runs with the env's own reward (no ViVa step)",
              file=sys.stderr)
    restore_step = patch_lerobot_rl(viva) if viva is not None else (lambda: None)
    restore_log = patch_episode_log(episode_log) if episode_log else (lambda: None)
    # lerobot's programs parse sys.argv themselves (lerobot.configs.parser.wrap).
    saved, sys.argv = sys.argv, [f"lerobot.rl.{program}", *theirs]
    try:
        if program == "actor":
            from lerobot.rl.actor import actor_cli

            actor_cli()
        else:
            from lerobot.rl.gym_manipulator import main as gym_manipulator_main

            gym_manipulator_main()
    finally:
        sys.argv = saved
        restore_log()
        restore_step()
        # lerobot's gym_manipulator leaves finalizing a recorded dataset to its writer's __del__ (it calls
        # finalize only before a push to the hub): collect now, so the files are whole when this returns.
        gc.collect()


if __name__ == "__main__":
    main()
