"""Glue between a command function and Hydra: structured-config schema, one-line errors.

Each command module does::

    @hydra_command("simulate", SimulateConfig)
    def main(cfg: SimulateConfig) -> None: ...

``configs/<name>.yaml`` lists ``<name>_schema`` first in its defaults, so Hydra validates every
override against the dataclass (a misspelt key or a wrong type fails at once).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from twopoint.errors import TwopointError

C = TypeVar("C")

CONFIG_PATH = "pkg://twopoint.configs"


def register_schema(name: str, schema: type, group: str | None = None) -> None:
    """Store ``schema`` in Hydra's ConfigStore as ``<name>_schema`` (in ``group`` if given)."""
    ConfigStore.instance().store(name=f"{name}_schema", node=schema, group=group)


def hydra_command(name: str, schema: type[C]) -> Callable[[Callable[[C], Any]], Callable[[], Any]]:
    """Turn ``fn(cfg: schema)`` into a Hydra app reading ``configs/<name>.yaml``.

    A :class:`TwopointError` becomes ``twopoint <name>: error: <message>`` on stderr and exit 2.
    """
    register_schema(name, schema)

    def decorate(fn: Callable[[C], Any]) -> Callable[[], Any]:
        @hydra.main(config_path=CONFIG_PATH, config_name=name, version_base="1.3")
        @functools.wraps(fn)
        def run(dcfg: DictConfig) -> Any:
            cfg = OmegaConf.to_object(dcfg)
            try:
                return fn(cfg)  # type: ignore[arg-type]
            except TwopointError as exc:
                print(f"twopoint {name}: error: {exc}", file=sys.stderr)
                raise SystemExit(2) from None

        return run

    return decorate
