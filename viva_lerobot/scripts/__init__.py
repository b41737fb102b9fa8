"""The console commands (pyproject.toml's [project.scripts]): each parses its config and calls the library.

Importing a command sets the toolkit's CPU default first, before any command module imports torch (OpenMP reads
its wait policy once, when torch loads): idle OpenMP threads sleep instead of spinning (sysutil.cpu_defaults;
`VIVA_CPU_DEFAULTS=0` leaves the environment as it is). The library itself changes no environment variable when
imported."""

from viva_lerobot.sysutil import cpu_defaults

cpu_defaults()
