"""A command's config composed as the CLI would, for library callers, benchmarks and tests.

``compose("drive", ["controller=stanley", "laps=1"])`` returns the ``DriveConfig`` that
``twopoint drive controller=stanley laps=1`` runs with: configs/drive.yaml, its groups and the
schema's defaults, validated. The command's module is imported first (it registers the schemas).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

from hydra import compose as hydra_compose
from hydra import initialize_config_module
from omegaconf import OmegaConf

from twopoint.app import command_words, refuse_unknown_keys

CONFIG_MODULE = "twopoint.configs"


def command_module(name: str) -> str:
    """The module that registers config ``name`` (``localize_evaluate`` for ``localize evaluate``)."""
    from twopoint.cli import COMMANDS  # the CLI table is the one map of commands to modules

    words = command_words(name)
    if words not in COMMANDS:
        raise KeyError(f"no command config named {name!r}; known: {', '.join(COMMANDS)}")
    return COMMANDS[words][0].partition(":")[0]


def compose(name: str, overrides: Sequence[str] = ()) -> Any:
    """The structured config object of command ``name`` with Hydra ``overrides`` applied."""
    importlib.import_module(command_module(name))
    with initialize_config_module(config_module=CONFIG_MODULE, version_base="1.3"):
        dcfg = hydra_compose(config_name=name, overrides=list(overrides))
    refuse_unknown_keys(dcfg, f"twopoint {command_words(name)}")
    return OmegaConf.to_object(dcfg)
