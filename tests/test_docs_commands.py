"""Every command that README.md and docs/*.md show parses, and every file they point to exists.

The commands are read from the pages themselves: each line of a ```bash block, and each inline code span
that starts with a command and has arguments. Each command is checked the cheapest way that still runs its
real parser, all in this one process:

- the toolkit's console commands (`viva-*`, `python -m viva_lerobot.scripts.X`, `accelerate launch -m ...`):
  `--help` once per command, then every example is parsed by the command's own parser (`cli.parse`: the
  recipe file is read, every option name, type and choice is checked) without running it;
- `python benchmarks/X.py`: `--help` once per script, then each example is parsed by the script's own
  argparse or draccus parser, stopped right after parsing;
- LeRobot's commands (`lerobot-*`): their `--help` (with the example's `--x.type=` choices), and every
  option the example shows must be in it; `accelerate launch` options against accelerate's parser;
- `make` targets in the Makefile, `pip install` extras in pyproject.toml, `pytest` paths and test names,
  `bash benchmarks/*.sh` scripts and their flags.

A line of a bash block that none of these recognises fails the test, so a page cannot show a command
that nothing checks. Python blocks must compile. Links to files and headings, and the repository paths
shown in code spans, must exist.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import re
import shlex
import sys
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest
from conftest import ROOT

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SCRIPTS = PYPROJECT["project"]["scripts"]  # viva-convert -> viva_lerobot.scripts.convert:main
EXTRAS = set(PYPROJECT["project"]["optional-dependencies"])
PREFIX_TOOLS = {"taskset": 2, "nice": 2}  # `taskset -c 0 CMD`, `nice -n 10 CMD`: words to skip
ENV_ASSIGNMENT = re.compile(r"^[A-Z_][A-Z0-9_]*=\S*$")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.DOTALL | re.MULTILINE)


def _page_text(page: Path) -> str:
    return page.read_text()


def _fenced(text: str) -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(text)]


def _without_fences(text: str) -> str:
    return FENCE.sub("", text)


def _logical_lines(block: str) -> list[str]:
    out, current = [], ""
    for line in block.splitlines():
        if line.rstrip().endswith("\\"):
            current += line.rstrip()[:-1] + " "
            continue
        out.append(current + line)
        current = ""
    if current:
        out.append(current)
    return [line for line in out if line.strip() and not line.strip().startswith("#")]


def _commands(words: list[str]) -> list[list[str]]:
    """Split a shell line on && and ;, drop environment assignments and `taskset`/`nice` prefixes, the
    project environment's `$V/bin/`, and the `...` that stands for more arguments."""
    commands, current = [], []
    for w in words + ["&&"]:
        if w in ("&&", ";", "||"):
            if current:
                commands.append(current)
            current = []
        else:
            current.append(w)
    out = []
    for cmd in commands:
        while cmd and ENV_ASSIGNMENT.match(cmd[0]):
            cmd = cmd[1:]
        while cmd and cmd[0] in PREFIX_TOOLS:
            cmd = cmd[1 + PREFIX_TOOLS[cmd[0]]:]
        if cmd:
            cmd = [cmd[0].removeprefix("$V/bin/"), *[w for w in cmd[1:] if w != "..."]]
            out.append(cmd)
    return out


def _shown_commands() -> tuple[list[tuple[str, list[str]]], list[tuple[str, str]]]:
    """(where, argv) of every command shown; (where, line) of bash lines that are only assignments."""
    shown, assignments = [], []
    for page in PAGES:
        text = _page_text(page)
        for lang, block in _fenced(text):
            if lang not in ("bash", "sh", "console", ""):
                continue
            for line in _logical_lines(block):
                if line.strip().startswith("V=$("):  # the project environment's folder, from scripts/env.sh
                    assignments.append((page.name, line))
                    continue
                words = shlex.split(line, comments=True)
                for cmd in _commands(words):
                    shown.append((f"{page.name}: {line.strip()[:100]}", cmd))
        for span in re.findall(r"`([^`]+)`", _without_fences(text)):
            span = " ".join(span.split())
            try:
                words = shlex.split(span)
            except ValueError:
                continue
            for cmd in _commands(words):
                # A command with arguments; a toolkit command's arguments are all --flags (`viva-train
                # precision: ...` is a line of its log, not a command).
                if len(cmd) > 1 and _kind(cmd) is not None and not (cmd[0] in SCRIPTS and not cmd[1].startswith("--")):
                    shown.append((f"{page.name}: `{span[:100]}`", cmd))
    return shown, assignments


def _kind(cmd: list[str]) -> str | None:
    name = cmd[0]
    if name in SCRIPTS:
        return "viva"
    if name in ("python", "python3"):
        if cmd[1:3] == ["-m", "pytest"]:
            return "pytest"
        if len(cmd) > 2 and cmd[1] == "-m" and cmd[2].startswith("viva_lerobot.scripts."):
            return "viva"
        if len(cmd) > 1 and cmd[1].startswith("benchmarks/") and cmd[1].endswith(".py"):
            return "benchmark"
        return None
    if name == "accelerate" and cmd[1:2] == ["launch"]:
        return "accelerate"
    if name.startswith("lerobot-"):
        return "lerobot"
    if name in ("make", "pip", "pytest"):
        return name
    if name == "bash" and len(cmd) > 1 and cmd[1].startswith("benchmarks/"):
        return "bash"
    return None


SHOWN, ASSIGNMENTS = _shown_commands()


def _by_kind() -> dict[str, list[tuple[str, list[str]]]]:
    groups = defaultdict(list)
    for where, cmd in SHOWN:
        groups[_kind(cmd) or "unknown"].append((where, cmd))
    return groups


GROUPS = _by_kind()


def _flags(cmd: list[str]) -> list[str]:
    return [w.split("=", 1)[0] for w in cmd if w.startswith("--")]


# --- what the pages show at all --------------------------------------------------------------------------

def test_every_shown_command_is_one_this_test_checks():
    assert not GROUPS.get("unknown"), "commands the docs show that no check covers:\n" + "\n".join(
        f"  {where}: {cmd}" for where, cmd in GROUPS["unknown"])
    for where, line in ASSIGNMENTS:
        assert line.strip() == "V=$(bash scripts/env.sh)", (where, line)
    # The pages show the main commands: not an empty extraction.
    shown = {cmd[0] for _, cmd in GROUPS["viva"]}
    assert {"viva-convert", "viva-train", "viva-eval-value", "viva-rl", "viva-sweep", "viva-demo",
            "viva-progress", "viva-report-card", "viva-eval-policy", "viva-merge-meta"} <= shown, shown
    assert len(GROUPS["benchmark"]) >= 15


def test_readme_gives_the_command_ci_runs_and_the_extras_of_pyproject():
    """CI (.ci/run) runs the README's test command; the README names every extra pyproject.toml has."""
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.startswith("#") and not line.startswith(("set ", "cd ", "export "))]
    readme = _page_text(ROOT / "README.md")
    bash_lines = [line.split("#")[0].strip() for lang, block in _fenced(readme) if lang == "bash"
                  for line in _logical_lines(block)]
    assert ci == ["make test"] and "make test" in bash_lines, (ci, bash_lines)
    named = set(re.findall(r"`([a-z]+)`", readme))
    assert EXTRAS <= named, f"extras the README does not name: {sorted(EXTRAS - named)}"


# --- the toolkit's own commands --------------------------------------------------------------------------

def _viva_module(cmd: list[str]) -> tuple[str, list[str]]:
    """(module, argv) of a toolkit command, however it is started."""
    if cmd[0] in SCRIPTS:
        return SCRIPTS[cmd[0]].split(":")[0], cmd[1:]
    if cmd[0] == "accelerate":
        i = cmd.index("-m")
        return cmd[i + 1], cmd[i + 2:]
    return cmd[2], cmd[3:]  # python -m viva_lerobot.scripts.X


def test_the_toolkit_commands_show_help_and_parse_every_example(monkeypatch):
    from viva_lerobot.scripts import cli

    examples = defaultdict(list)
    for where, cmd in GROUPS["viva"] + GROUPS["accelerate"]:
        if cmd[0] == "accelerate" and "-m" not in cmd:
            continue
        module, argv = _viva_module(cmd)
        examples[module].append((where, argv))
    assert examples
    parsed: list = []
    monkeypatch.setattr(cli, "run", lambda name, cls, fn, argv=None: parsed.append(cli.parse(name, cls, argv)))
    failures = []
    for module, cases in sorted(examples.items()):
        main = importlib.import_module(module).main
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as e:
            main(["--help"])
        assert e.value.code == 0 and out.getvalue().startswith("usage:"), module
        for where, argv in cases:
            err = io.StringIO()
            if module == "viva_lerobot.scripts.hilserl":
                # viva-hilserl hands everything but --viva_reward.* to lerobot's own program, which would run:
                # here its program name and its own settings are checked, and its pass-through split.
                from viva_lerobot.scripts import hilserl

                assert argv and argv[0] in hilserl.PROGRAMS, (where, argv)
                ours, _theirs = hilserl.split_args(argv[1:])
                try:
                    with contextlib.redirect_stderr(err):
                        parsed.append(hilserl.parse_viva(ours))
                except SystemExit as e:
                    failures.append(f"{where}\n    {module} {argv}: exit {e.code}: {err.getvalue().strip()[-500:]}")
                continue
            try:
                with contextlib.redirect_stderr(err):
                    main(argv)
            except SystemExit as e:
                failures.append(f"{where}\n    {module} {argv}: exit {e.code}: {err.getvalue().strip()[-500:]}")
    assert not failures, "examples that do not parse:\n" + "\n".join(failures)
    assert len(parsed) == sum(len(c) for c in examples.values())


# --- the benchmark scripts -------------------------------------------------------------------------------

class _Parsed(Exception):
    """Raised right after a benchmark's own parser has read its arguments: nothing runs."""


def _load_benchmark(path: Path, monkeypatch):
    name = f"_docs_bench_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


def test_the_benchmark_scripts_show_help_and_parse_every_example(monkeypatch):
    import draccus

    examples = defaultdict(list)
    for where, cmd in GROUPS["benchmark"]:
        examples[cmd[1]].append((where, cmd[2:]))
    real_argparse, real_draccus = argparse.ArgumentParser.parse_args, draccus.parse

    def argparse_then_stop(self, args=None, namespace=None):
        real_argparse(self, args, namespace)
        raise _Parsed

    def draccus_then_stop(*a, **k):
        real_draccus(*a, **k)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", argparse_then_stop)
    monkeypatch.setattr(draccus, "parse", draccus_then_stop)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    failures = []
    for script, cases in sorted(examples.items()):
        path = ROOT / script
        assert path.is_file(), f"{cases[0][0]}: no such script {script}"
        main = _load_benchmark(path, monkeypatch).main
        for where, argv in [("--help", ["--help"]), *cases]:
            monkeypatch.setattr(sys, "argv", [script, *argv])
            out, err = io.StringIO(), io.StringIO()
            try:
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                    main()
                failures.append(f"{where}: {script} {argv} ran past its parser")
            except _Parsed:
                if argv == ["--help"]:
                    failures.append(f"{script} --help did not stop")
            except SystemExit as e:
                ok = argv == ["--help"] and e.code in (0, None) and "usage" in out.getvalue()
                if not ok:
                    failures.append(f"{where}\n    {script} {argv}: exit {e.code}: {err.getvalue().strip()[-500:]}")
    assert not failures, "benchmark commands that do not parse:\n" + "\n".join(failures)


def test_the_shell_scripts_exist_and_take_the_flags_shown():
    for where, cmd in GROUPS["bash"]:
        script = ROOT / cmd[1]
        assert script.is_file(), where
        for flag in _flags(cmd):
            assert flag in script.read_text(), (where, flag)


# --- other tools' commands -------------------------------------------------------------------------------

def test_lerobot_commands_show_help_with_the_options_shown(monkeypatch):
    from importlib.metadata import entry_points

    entry = {e.name: e for e in entry_points(group="console_scripts")}
    failures = []
    cases = defaultdict(list)
    for where, cmd in GROUPS["lerobot"]:
        types = tuple(w for w in cmd[1:] if re.match(r"--[\w.]*type=", w))
        cases[(cmd[0], types)].append((where, cmd))
    for (name, types), shown in sorted(cases.items()):
        assert name in entry, f"{shown[0][0]}: {name} is not installed"
        main = entry[name].load()
        monkeypatch.setattr(sys, "argv", [name, *types, "--help"])
        out = io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()), \
                pytest.raises(SystemExit) as e:
            main()
        assert e.value.code in (0, None), (name, types)
        options = set(re.findall(r"--[\w.-]+", out.getvalue()))
        for where, cmd in shown:
            missing = [f for f in _flags(cmd) if f not in options]
            if missing:
                failures.append(f"{where}: {name} has no {missing}")
    assert not failures, "\n".join(failures)


def test_accelerate_launch_takes_the_options_shown():
    from accelerate.commands.launch import launch_command_parser

    options = {s for a in launch_command_parser()._actions for s in a.option_strings}
    for where, cmd in GROUPS["accelerate"]:
        launcher = cmd[2:cmd.index("-m")] if "-m" in cmd else cmd[2:]
        for flag in _flags(launcher):
            assert flag in options, (where, flag)


def test_make_targets_pip_extras_and_pytest_paths_exist():
    makefile = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([\w-]+):", makefile, re.MULTILINE))
    for where, cmd in GROUPS["make"]:
        assert set(cmd[1:]) <= targets, (where, cmd)
    for where, cmd in GROUPS["pip"]:
        assert cmd[1] in ("install", "freeze", "check"), (where, cmd)
        for w in cmd[2:]:
            m = re.fullmatch(r"\.\[([\w,]+)\]", w)
            if m:
                assert set(m.group(1).split(",")) <= EXTRAS, (where, w)
            else:
                assert w in ("-e", ".", "--no-deps") or re.fullmatch(r"[\w-]+==[\d.]+", w), (where, w)
    for where, cmd in GROUPS["pytest"]:
        args = cmd[3:] if cmd[0].startswith("python") else cmd[1:]
        skip_next = False
        for w in args:
            if skip_next:
                skip_next = False
                continue
            if w in ("-k", "-m", "-p"):
                skip_next = True
                continue
            if w.startswith("-"):
                assert w in ("-q", "-s", "-x", "-ra", "-v"), (where, w)
                continue
            path, _, name = w.partition("::")
            assert (ROOT / path).is_file(), (where, path)
            if name:
                assert f"def {name}(" in (ROOT / path).read_text(), (where, name)


# --- links and paths -------------------------------------------------------------------------------------

def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors of a markdown page."""
    out = set()
    for line in _without_fences(_page_text(page)).splitlines():
        m = re.match(r"^#{1,6} (.*)", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            out.add(slug)
    return out


def test_links_point_to_files_and_headings_that_exist():
    failures = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)\s]+)\)", _without_fences(_page_text(page))):
            if re.match(r"https?://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                failures.append(f"{page.name}: {target}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                failures.append(f"{page.name}: {target}: no such heading")
    assert not failures, "\n".join(failures)


def _expand_braces(path: str) -> list[str]:
    m = re.search(r"\{([^{}]*)\}", path)
    if not m:
        return [path]
    return [p for alt in m.group(1).split(",") for p in _expand_braces(path[:m.start()] + alt + path[m.end():])]


def test_repository_paths_shown_exist():
    roots = ("viva_lerobot/", "benchmarks/", "recipes/", "results/", "tests/", "converters/", "scripts/", "docs/")
    failures = []
    for page in PAGES:
        for span in re.findall(r"`([^`]+)`", _without_fences(_page_text(page))):
            for word in span.split():
                word = word.strip("(),;:'\"").split("::")[0].split("=")[-1]
                if not word.startswith(roots) or "<" in word:
                    continue
                for path in _expand_braces(word.rstrip(".")):
                    if not (list(ROOT.glob(path)) if "*" in path else (ROOT / path).exists()):
                        failures.append(f"{page.name}: {path}")
    assert not failures, "paths the docs show that do not exist:\n" + "\n".join(sorted(set(failures)))


def test_python_examples_compile():
    for page in PAGES:
        for lang, block in _fenced(_page_text(page)):
            if lang == "python":
                compile(block, f"{page.name} python block", "exec")
