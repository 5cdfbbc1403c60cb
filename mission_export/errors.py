"""Exceptions of the mission exporter (user-caused; the CLI prints the one-line message and exits 2)."""
from __future__ import annotations

from ebtas_mav.errors import EbtasError


class MissionFileError(EbtasError, ValueError):
    """A malformed or truncated ``.waypoints`` / ``.plan`` file; the message names the file and the line."""

    exit_code = 2


class ExportError(EbtasError, ValueError):
    """Export options or a plan that cannot become a mission (bad option value, a UAV without segments)."""

    exit_code = 2


def read_mission_text(path) -> str:
    """The text of a mission file, or a one-line :class:`MissionFileError` naming it."""
    from pathlib import Path

    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{path}: cannot read: {exc}") from None
