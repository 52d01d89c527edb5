"""Where config files live: ``OFFBOARD_CONFIG_DIR``, else the repository's ``mission_configs/``,
else ``/etc/offboard/mission_configs`` (an installed drone). Short names resolve to
``<dir>/<kind>/<name>.yaml``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from offboard.config.errors import ConfigError

Kind = Literal["scenarios", "vehicles", "gains", "missions"]
KINDS: tuple[str, ...] = ("scenarios", "vehicles", "gains", "missions")
ENV_VAR = "OFFBOARD_CONFIG_DIR"
SYSTEM_DIR = Path("/etc/offboard/mission_configs")
_REPO_DIR = Path(__file__).resolve().parents[2] / "mission_configs"


def config_dir() -> Path:
    """The config root (see module docstring); the environment variable wins when set."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    if _REPO_DIR.is_dir():
        return _REPO_DIR
    return SYSTEM_DIR


def list_names(kind: Kind) -> list[str]:
    """Short names of the YAML files of one kind, sorted."""
    if kind not in KINDS:
        raise ValueError(f"unknown config kind {kind!r}; expected one of {', '.join(KINDS)}")
    d = config_dir() / kind
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.yaml"))


def resolve(kind: Kind, name_or_path: str | Path) -> Path:
    """A path to an existing file: an existing path as given, else ``<dir>/<kind>/<name>.yaml``.
    ConfigError (naming the candidates) when neither exists."""
    if kind not in KINDS:
        raise ValueError(f"unknown config kind {kind!r}; expected one of {', '.join(KINDS)}")
    given = Path(name_or_path)
    if given.is_file():
        return given
    text = str(name_or_path)
    looks_like_path = "/" in text or text.endswith((".yaml", ".yml"))
    if not looks_like_path:
        candidate = config_dir() / kind / f"{text}.yaml"
        if candidate.is_file():
            return candidate
        known = ", ".join(list_names(kind)) or "none"
        raise ConfigError(candidate, "", f"no such {kind[:-1]} {text!r}; known: {known}")
    raise ConfigError(given, "", "no such file")
