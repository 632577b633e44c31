"""Task understanding: the task tuple C = (object, action, lambda), resolved before any stage runs.

Reads   ``command`` (optional natural-language command), the chosen ``object``/``action``/``mode``
        groups and ``mode.lambda``; the parser named by ``parser.name`` (stages/command_parser.py).
Writes  the ``task`` node of the config: {object, action, mode, lambda, command, parser}.

A command decides the object, action and mode; the config is then recomposed with those group
choices, so everything downstream (keys, stages) sees one consistent configuration. An explicit
override that contradicts the command is an error rather than a silent choice.
"""

from __future__ import annotations

import math

from omegaconf import DictConfig

from .errors import UserError

TASK_GROUPS = ("object", "action", "mode")


def parse(cfg: DictConfig) -> dict[str, str] | None:
    """Group choices named by ``cfg.command``, or None when there is no command (null)."""
    if cfg.get("command") is None:
        return None
    from .command_parser import parse_command

    return parse_command(str(cfg.command), cfg.parser)


def command_overrides(parsed: dict[str, str], explicit: list[str]) -> list[str]:
    """Hydra overrides that select the command's groups; conflicts with explicit ones are errors."""
    given = dict(o.split("=", 1) for o in explicit if "=" in o and not o.startswith(("+", "~")))
    overrides = []
    for group in TASK_GROUPS:
        wanted = parsed[group]
        if group in given and given[group] != wanted:
            raise UserError(f"{group}={given[group]}: contradicts the command, which asks for "
                            f"{group} {wanted} (drop one of them)")
        overrides.append(f"{group}={wanted}")
    return overrides


def check_lambda(value) -> float:
    """lambda as a float in [0, 1], or a UserError naming the value."""
    try:
        lam = float(value)
    except (TypeError, ValueError):
        lam = math.nan
    if not 0.0 <= lam <= 1.0:  # also rejects NaN
        raise UserError(f"mode.lambda={value}: expected a number in [0, 1] "
                        "(or mode=gently|default|firmly)")
    return lam


def task_tuple(cfg: DictConfig) -> dict:
    """The resolved task tuple of an already (re)composed config."""
    return {
        "object": str(cfg.object.name),
        "action": str(cfg.action.name),
        "mode": str(cfg.mode.name),
        "lambda": check_lambda(cfg.mode.get("lambda")),
        "command": None if not cfg.get("command") else str(cfg.command),
        "parser": str(cfg.parser.name),
    }
