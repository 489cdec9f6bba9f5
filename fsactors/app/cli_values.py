"""Option values the ``fsactors`` commands check as they read them (a module of its own so
that a command registered from elsewhere need not import the CLI)."""

from __future__ import annotations

import typer


def host_port(value: str) -> str:
    """``HOST:PORT`` (port 1..65535), checked when the option is read."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or any(c.isspace() for c in host):
        raise typer.BadParameter(f"expected HOST:PORT, got {value!r}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise typer.BadParameter(f"port must be 1..65535, got {port!r}")
    return value
