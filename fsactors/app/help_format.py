"""How the ``fsactors`` commands lay out their help."""

from __future__ import annotations

from typing import Any

from typer.core import TyperArgument, TyperCommand


class PlainCommand(TyperCommand):
    """A command whose help lists each argument by its metavar and help alone (typer puts a
    type label such as ``<str>`` beside the metavar)."""

    def format_options(self, ctx: Any, formatter: Any) -> None:
        args, opts = [], []
        for p in self.get_params(ctx):
            if isinstance(p, TyperArgument):
                args.append((p.metavar or (p.name or "").upper(), p.help or ""))
            elif (rec := p.get_help_record(ctx)) is not None:
                opts.append(rec)
        for title, rows in (("Arguments", args), ("Options", opts)):
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)
