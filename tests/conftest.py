"""Shared test helpers: compose the real Hydra config (lightning-hydra-template style)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONF_DIR = REPO / "conf"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import stages  # noqa: E402,F401  before any test module loads numpy or torch: it pins their CPU code paths


def compose_config(overrides: list[str] | None = None):
    """The resolved run config for ``overrides``, as ``python run.py <overrides>`` would see it."""
    from hydra import compose, initialize_config_dir

    from stages import cli

    cli.register_resolvers()
    overrides = list(overrides or [])
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
        return cli.resolve_config(cfg, overrides)


@pytest.fixture
def compose():
    return compose_config
