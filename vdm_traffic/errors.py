"""The one user-facing error type: a bad input described in one line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from vdm_traffic._toml import tomllib


class InputError(Exception):
    """Bad user input (file, field, vehicle...). The CLI prints the message and exits 2."""


class OutputError(Exception):
    """A run's outputs could not be written (disk full, permissions): what was written is kept.
    The CLI prints the message and exits 1."""


def one_line(err: BaseException) -> str:
    """The message of `err` on one line; other errors than InputError say their type ("OSError: ...")."""
    text = " ".join(str(err).split())
    if isinstance(err, InputError) and text:
        return text
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def check_out_dir(out_dir: Path) -> None:
    """An output directory argument may be new or a directory, not a file."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir}: exists and is not a directory")


def read_toml(path: Path, kind: str = "file") -> dict[str, Any]:
    """The TOML file at `path`; an InputError naming it (and `kind`, e.g. "scenario file") when it
    is missing, a directory, unreadable or not valid TOML."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: {kind} not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a {kind}") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{path}: not valid TOML: {err}") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from None


def describe_validation_error(source: str, err: ValidationError) -> str:
    """One line naming the field(s) at fault, e.g. ``my.toml: mass: Input should be > 0``."""
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "missing field"
        elif "input" in e and e["type"] not in ("value_error", "assertion_error"):
            msg = f"{msg} (got {e['input']!r})"
        parts.append(f"{loc}: {msg}")
    more = f" (and {len(parts) - 2} more)" if len(parts) > 2 else ""
    return f"{source}: " + "; ".join(parts[:2]) + more
