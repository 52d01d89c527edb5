"""The one error type of the config layer: it names the file, the key and the rule broken."""

from __future__ import annotations

from pathlib import Path


class ConfigError(ValueError):
    """A config file breaks a rule. ``str()`` is ``"FILE: KEY: RULE"`` (``"FILE: RULE"`` when
    the rule concerns the whole file); ``key`` is a dotted path such as
    ``trajectory.radius_m`` or ``trajectory.segments[1].duration_s``; ``line`` is set for YAML
    syntax errors (1-based)."""

    def __init__(self, file: str | Path, key: str, rule: str, line: int | None = None) -> None:
        super().__init__(f"{file}: {key}: {rule}" if key else f"{file}: {rule}")
        self.file = str(file)
        self.key = key
        self.rule = rule
        self.line = line
