"""The one user-facing error type: a bad input described in one line."""

from __future__ import annotations

from pydantic import ValidationError


class InputError(Exception):
    """Bad user input (file, field, vehicle...). The CLI prints the message and exits 2."""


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
