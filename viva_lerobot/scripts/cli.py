"""What every console command shares: draccus parsing and one-line errors with a non-zero exit.

- A bad setting (an unknown flag, a value of the wrong type, a value a config's `__post_init__`
  refuses, a recipe file that does not exist or does not parse) is one line,
  `<command>: error: ...`, and exit code 2, like argparse's own usage errors.
- A VivaError while running (bad input, a missing file) is the same one line and exit 2.
- A list or tuple of numbers (`--agent.hidden_dims`) is read in the form --help shows
  (`--agent.hidden_dims 256 256`), as `256,256`, and as draccus's own `'[256,256]'`.
- `--config_path` takes any recipe file, or the name of a packaged recipe (`rl_pointmaze_corrupt`,
  `recipes/rl_pointmaze_corrupt.yaml` outside the clone): viva_lerobot.recipe_files.
- `--<field>.discover_packages_path=PKG`, as LeRobot's parser has it: for a field that is a registry
  of choices (`--env.type`, `--source.type`, `--model.type`, `--reward_model.type`), PKG and its
  submodules are imported before parsing (lerobot.configs.parser.load_plugin), so a third-party
  package registers more choices.
- `--help` is scoped, as LeRobot's: the options of the choices given (`--env.type=roboverse`, in the
  recipe or on the command line; `--method=jsrl` adds `--jsrl.*`), otherwise each choice field's list
  with how to see one, and the renamed settings.
- Ctrl-C and SIGTERM both stop the run through the same path (exit 130 / 143), so the
  `finally` and `except BaseException` clean-ups (temporary folders, writer threads) run for
  both. Only SIGKILL leaves debris; the next run cleans it (see data/dataset_folder.py, clean_stale_temporaries).
- Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import signal
import sys
import textwrap
from collections.abc import Callable
from typing import TypeVar

import draccus

from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import set_command

T = TypeVar("T")
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that clean-up code runs as for Ctrl-C."""


def _config_errors() -> tuple[type[BaseException], ...]:
    """What draccus and the YAML reader raise for a bad setting or recipe file."""
    import yaml

    errors: list[type[BaseException]] = [VivaError, FileNotFoundError, IsADirectoryError, yaml.YAMLError,
                                         ValueError, TypeError, KeyError]
    for name in ("ParsingError", "DecodingError", "EncodingError"):
        err = getattr(draccus.utils, name, None)
        if isinstance(err, type):
            errors.append(err)
    return tuple(errors)


def _type_hint(class_path: str) -> str:
    """'add --<field>.type=<one of a, b, c>' for a draccus choice registry named by its import path."""
    import importlib

    module, _, name = class_path.rpartition(".")
    try:
        choices = list(getattr(importlib.import_module(module), name).get_known_choices())
    except (ImportError, AttributeError):
        return "add its --<field>.type=..."
    return f"add its --<field>.type=<one of {', '.join(choices)}> (e.g. --source.type=..., --model.type=...)"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    # draccus wraps an error of a nested config: keep the field and the underlying message.
    nested = re.search(r'Failed when parsing value=.* into field "(?:.*\.)?([\w.]+)" of type .*Underlying error is '
                       r'"(?:\w*(?:Error|Exception): )?(.*)"$', text)
    if nested:
        text = nested.group(2)
    untyped = re.search(r"Expected a dict with a 'type' key for <class '([\w.]+)'>, got (\{.*\})", text)
    if untyped:
        text = f"the options {untyped.group(2)} belong to a config that needs its type first: " + _type_hint(untyped.group(1))
    return text if len(text) <= 600 else text[:600] + " ..."


_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _number_sequence_type(config_class: type, dotted: str) -> type | None:
    """int or float when the flag `dotted` of `config_class` is a list or tuple of that type (through
    nested dataclasses; a field of a choice registry, whose class the command line picks: None)."""
    import dataclasses
    import types
    import typing

    cls, parts = config_class, dotted.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(cls):
            return None
        try:
            hint = typing.get_type_hints(cls).get(part)
        except Exception:  # noqa: BLE001  (an annotation that does not resolve: leave the flag alone)
            return None
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            hint = args[0] if len(args) == 1 else None
        if hint is None:
            return None
        if i < len(parts) - 1:
            cls = hint
            continue
        if typing.get_origin(hint) in (list, tuple):
            args = {a for a in typing.get_args(hint) if a is not Ellipsis}
            if len(args) == 1 and args <= {int, float}:
                return args.pop()
    return None


def _bracket_number_lists(config_class: type, argv: list[str]) -> list[str]:
    """`--agent.hidden_dims 32 32` (what --help's `int [int, ...]` suggests), `--agent.hidden_dims=32,32`,
    `=32 32`, `=(32,32)` and `=32` become `--agent.hidden_dims=[32,32]`, the form draccus reads, for
    flags that are lists or tuples of numbers. Anything else is passed on as it was."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        i += 1
        if not arg.startswith("--"):
            out.append(arg)
            continue
        flag, eq, value = arg[2:].partition("=")
        if _number_sequence_type(config_class, flag) is None:
            out.append(arg)
            continue
        if eq:
            inner = value.strip()
            if inner[:1] + inner[-1:] == "()":
                inner = inner[1:-1]
            items = [x for x in re.split(r"[\s,]+", inner) if x]
            if inner[:1] != "[" and items and all(_NUMBER.fullmatch(x) for x in items):
                arg = f"--{flag}=[{','.join(items)}]"
            out.append(arg)
            continue
        items = []
        while i < len(argv) and _NUMBER.fullmatch(argv[i].strip().rstrip(",")):
            items.append(argv[i].strip().rstrip(","))
            i += 1
        out.append(f"--{flag}=[{','.join(items)}]" if items else arg)
    return out


def _packaged_recipes(argv: list[str]) -> list[str]:
    """`--config_path=X` (or `--config_path X`) with X a file as it was, else the packaged recipe X names."""
    from viva_lerobot.recipe_files import recipe_path

    out = list(argv)
    for i, arg in enumerate(out):
        if arg.startswith("--config_path="):
            value = arg.split("=", 1)[1]
            out[i] = f"--config_path={recipe_path(value)}" if value else arg
        elif arg == "--config_path" and i + 1 < len(out) and not out[i + 1].startswith("--"):
            out[i + 1] = str(recipe_path(out[i + 1]))
    return out


def _path_short_forms(config_class: type, argv: list[str]) -> list[str]:
    """`--value=PATH` as `--value.path=PATH` (and `--policy=PATH` as `--policy.path=PATH`): for a field whose config
    is a reference with a `path` (refs.ValueRef, eval-policy's PolicyPathConfig), a value that is not a config file
    (.yaml, .yml, .json, what draccus reads for `--value`) is the path itself, the form a user first guesses."""
    import dataclasses
    import typing

    if not dataclasses.is_dataclass(config_class):
        return argv
    try:
        hints = typing.get_type_hints(config_class)
    except Exception:  # noqa: BLE001  (an annotation that does not resolve: no short forms)
        return argv
    refs = {name for name, hint in hints.items()
            if dataclasses.is_dataclass(hint) and {f.name for f in dataclasses.fields(hint)} == {"path"}}
    out = []
    for arg in argv:
        flag, eq, value = arg[2:].partition("=") if arg.startswith("--") else ("", "", "")
        if eq and flag in refs and not value.lower().endswith((".yaml", ".yml", ".json")):
            arg = f"--{flag}.path={value}"
        out.append(arg)
    return out


def parse(name: str, config_class: type[T], argv: list[str] | None) -> T:
    """The config from the command line; a bad setting exits 2 with one line naming it."""
    captured = io.StringIO()
    args = list(sys.argv[1:] if argv is None else argv)
    args = _load_plugins(name, config_class, args)
    args = _packaged_recipes(args)
    args = _path_short_forms(config_class, args)
    if "--help" in args or "-h" in args:
        print_help(name, config_class, args)
        raise SystemExit(0)
    try:
        args = _bracket_number_lists(config_class, args)
        # argparse prints the whole usage (hundreds of lines for a nested config) before its error
        # line: keep only the error line.
        with contextlib.redirect_stderr(captured):
            return draccus.parse(config_class=config_class, args=args)
    except SystemExit as e:
        if e.code in (0, None):
            raise
        lines = [line for line in captured.getvalue().splitlines() if line.strip()]
        msg = lines[-1] if lines else f"bad arguments (exit {e.code})"
        msg = msg.split("error:", 1)[1].strip() if "error:" in msg else msg
        _fail(name, f"{msg} (see --help)")
    except _config_errors() as e:
        text = _one_line(e)
        _fail(name, text if isinstance(e, VivaError) or "Underlying error" in str(e) else f"bad setting: {text}")
    raise AssertionError("unreachable")


def _config_path_arg(args: list[str]) -> tuple[int, str] | None:
    """(position, value) of `--config_path=X` / `--config_path X` in args."""
    for i, arg in enumerate(args):
        if arg.startswith("--config_path="):
            return i, arg.split("=", 1)[1]
        if arg == "--config_path" and i + 1 < len(args):
            return i + 1, args[i + 1]
    return None


def _read_recipe(path: str) -> dict | None:
    """A recipe file's mapping (None: not a readable mapping, left for draccus's own error)."""
    from draccus.cfgparsing import load_config

    try:
        with open(path, encoding="utf-8") as f:
            data = load_config(f, file=path)
    except Exception:  # noqa: BLE001  (a missing or bad file: draccus reports it, as before)
        return None
    return data if isinstance(data, dict) else None


def choice_fields(config_class: type, prefix: str = "") -> dict[str, tuple[type, str | None]]:
    """{dotted field: (its choice registry, the default choice's name or None)} of every field of
    `config_class` that is a draccus choice registry (`--<field>.type=...`), nested ones included (those
    inside a registry: of its base class)."""
    import dataclasses
    import types
    import typing

    out: dict[str, tuple[type, str | None]] = {}
    try:
        hints = typing.get_type_hints(config_class)
    except Exception:  # noqa: BLE001
        return out
    for f in dataclasses.fields(config_class):
        hint = hints.get(f.name)
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            hint = args[0] if len(args) == 1 else None
        if not (isinstance(hint, type) and dataclasses.is_dataclass(hint)):
            continue
        dotted = f"{prefix}{f.name}"
        if issubclass(hint, draccus.ChoiceRegistry):
            default = None
            if f.default_factory is not dataclasses.MISSING:
                with contextlib.suppress(Exception):
                    default = hint.get_choice_name(type(f.default_factory()))
            out[dotted] = (hint, default)
        if hint is not config_class:
            out.update(choice_fields(hint, dotted + "."))
    return out


def _load_plugins(name: str, config_class: type, args: list[str]) -> list[str]:
    """Import the package of every `--<field>.discover_packages_path=PKG` (LeRobot's flag and loader) and
    drop the flag; a field that is not a choice of this command, or a package that does not import, is
    one line and exit 2."""
    from lerobot.configs import parser as lerobot_parser

    plugins = lerobot_parser.parse_plugin_args(lerobot_parser.PLUGIN_DISCOVERY_SUFFIX, args)
    if not plugins:
        return args
    fields = choice_fields(config_class)
    for flag, package in plugins.items():
        field = flag.removesuffix("." + lerobot_parser.PLUGIN_DISCOVERY_SUFFIX)
        if field not in fields:
            have = ", ".join(f"--{f}.{lerobot_parser.PLUGIN_DISCOVERY_SUFFIX}" for f in fields) or "none"
            _fail(name, f"--{flag}: {field!r} is not a field with choices here (this command's: {have})")
        try:
            lerobot_parser.load_plugin(package)
        except lerobot_parser.PluginLoadError as e:
            _fail(name, f"--{flag}={package}: {_one_line(e)}")
        args = lerobot_parser.filter_arg(flag, args)
    return args


# --- scoped --help -------------------------------------------------------------------------------------

def _lookup(mapping: dict, path: list[str]):
    """mapping[a][b]... for the dotted path a.b..., None where it is not there."""
    for key in path:
        if not isinstance(mapping, dict) or key not in mapping:
            return None
        mapping = mapping[key]
    return mapping


def _chosen(config_class: type, args: list[str], fields: dict) -> dict[str, str]:
    """{dotted setting: value} of the choices that scope --help: each choice field's `type` and each
    setting named in the config's HELP_ONLY_WITH, from the command line, else the recipe file."""
    wanted = [f"{f}.type" for f in fields] + sorted({s for s, _ in getattr(config_class, "HELP_ONLY_WITH", {}).values()})
    found = _config_path_arg(args)
    recipe = (_read_recipe(found[1]) or {}) if found else {}
    chosen = {}
    for dotted in wanted:
        for i, arg in enumerate(args):
            if arg.startswith(f"--{dotted}="):
                chosen[dotted] = arg.split("=", 1)[1]
            elif arg == f"--{dotted}" and i + 1 < len(args):
                chosen[dotted] = args[i + 1]
        if dotted not in chosen:
            value = _lookup(recipe, dotted.split("."))
            if isinstance(value, (str, int, float)):
                chosen[dotted] = str(value)
    return chosen


def help_text(name: str, config_class: type, args: list[str]) -> str:
    """The --help of a command: LeRobot's scoped help (lerobot.configs.parser: a choice field's options
    only for the choice given) with this toolkit's usage line and a closing list of the choices and
    the renamed settings."""
    import dataclasses
    import warnings

    from draccus.help_formatter import SimpleHelpFormatter
    from draccus.wrappers import DataclassWrapper
    from draccus.wrappers.suppressing_argparse import SuppressingArgumentParser
    from lerobot.configs.parser import PLUGIN_DISCOVERY_SUFFIX

    try:  # lerobot 0.6's own scoped registration (a choice field: only the chosen choice's options)
        from lerobot.configs.parser import _register_scoped_actions
    except ImportError:  # a lerobot without it: every option, as draccus prints them
        def _register_scoped_actions(wrapper, parser, cli_args):
            wrapper.register_actions(parser)

    fields = choice_fields(config_class)
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        logging.disable(logging.WARNING)
        try:
            chosen = _chosen(config_class, args, fields)
        finally:
            logging.disable(logging.NOTSET)
    only_with = getattr(config_class, "HELP_ONLY_WITH", {})
    defaults = {f.name: f.default for f in dataclasses.fields(config_class)}
    hidden = {group for group, (setting, values) in only_with.items()
              if chosen.get(setting, defaults.get(setting)) not in values}
    wrapper = DataclassWrapper(config_class)
    wrapper._children = [c for c in wrapper._children if c.name not in hidden]
    parser = SuppressingArgumentParser(
        prog=name, formatter_class=SimpleHelpFormatter,
        usage=f"{name} [--config_path=RECIPE] [--<setting>=VALUE ...]")
    parser.add_argument("--config_path", type=str,
                        help="a recipe file, or the name of a packaged recipe (recipes/*.yaml); flags override it")
    scoped = [f"--{k}={v}" for k, v in chosen.items()]
    _register_scoped_actions(wrapper, parser, scoped)
    out = io.StringIO()
    parser.print_help(out)
    notes = []
    open_choices = [(f, reg, d) for f, (reg, d) in fields.items() if f"{f}.type" not in chosen]
    if open_choices:
        notes.append("choices (`--<field>.type=<choice> --help` shows that choice's options):")
        for f, reg, default in open_choices:
            notes.append(f"  --{f}.type: {', '.join(reg.get_known_choices())}"
                         + (f" (default: {default})" if default else ""))
    for group in sorted(hidden):
        setting, values = only_with[group]
        notes.append(f"--{group}.*: only with --{setting}={' or '.join(values)} (add it to --help to see them)")
    if fields:
        notes.append(f"plugins: --<field>.{PLUGIN_DISCOVERY_SUFFIX}=PKG imports PKG first, so that its choices "
                     f"register (fields: {', '.join(fields)})")
    wrapped = [textwrap.fill(n, 100, subsequent_indent="    ", break_on_hyphens=False, break_long_words=False)
               for n in notes]
    # draccus lists a nested group's config-file option by the group's last name, so `--goal.dataset` shows up as a
    # second `--dataset str  Config file for dataset`: keep each such line once.
    seen, lines = set(), []
    for line in out.getvalue().rstrip().splitlines():
        if "Config file for" in line:
            if line in seen:
                continue
            seen.add(line)
        lines.append(line)
    return "\n".join(lines) + ("\n\n" + "\n".join(wrapped) if wrapped else "") + "\n"


def print_help(name: str, config_class: type, args: list[str]) -> None:
    print(help_text(name, config_class, args), end="")


def _fail(name: str, message: str, code: int = EXIT_USER_ERROR):
    print(f"{name}: error: {message}", file=sys.stderr)
    sys.exit(code)


def _on_sigterm(signum, frame):
    raise Terminated()


def run(name: str, config_class: type[T], fn: Callable[[T], object], argv: list[str] | None = None) -> None:
    """Parse `config_class` from the command line (`--config_path=...` and `--a.b=c` overrides), run `fn`."""
    set_command([name, *(sys.argv[1:] if argv is None else argv)])
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cfg = parse(name, config_class, argv)
    previous = None
    with contextlib.suppress(ValueError):  # ValueError: not the main thread (then SIGTERM keeps its default)
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        fn(cfg)
    except VivaError as e:
        _fail(name, str(e))
    except Terminated:
        _fail(name, "terminated (SIGTERM); temporary files were removed", EXIT_TERMINATED)
    except KeyboardInterrupt:
        _fail(name, "interrupted", EXIT_INTERRUPTED)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
