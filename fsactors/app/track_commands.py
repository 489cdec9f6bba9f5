"""``fsactors track``: convert track files between the formats teams use (EUFS CSV, FSDS CSV,
FSSIM YAML, PacSim YAML) and write generated autocross/trackdrive layouts. Bad input is one
line on stderr and exit status 2."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from fsactors.app.help_format import PlainCommand

FORMAT_HELP = ("eufs or fsds (.csv), fssim or pacsim (.yaml); default from OUT's extension "
               "(.csv: eufs; a .yaml needs --to)")


class Format(str, Enum):
    eufs = "eufs"
    fsds = "fsds"
    fssim = "fssim"
    pacsim = "pacsim"


class Kind(str, Enum):
    skidpad = "skidpad"
    acceleration = "acceleration"
    autocross = "autocross"
    trackdrive = "trackdrive"
    custom = "custom"


class CircuitKind(str, Enum):
    autocross = "autocross"
    trackdrive = "trackdrive"


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def output_format(out: Path, to: Format | None) -> str:
    """The format OUT is written in: ``--to``, else its extension (``.csv``: EUFS); a
    ``--to`` that does not fit the extension, or an extension no format has, is an error."""
    from fsactors.sim.track_formats import EXTENSIONS

    ext = out.suffix.lower().replace(".yml", ".yaml")
    if to is None:
        if ext == ".csv":
            return "eufs"
        if ext == ".yaml":
            _fail(f"--to: {out.name} is YAML, which is fssim or pacsim: say which with --to")
        _fail(f"{out}: unknown extension {out.suffix!r} (expected .csv or .yaml)")
    if EXTENSIONS[to.value] != ext:
        _fail(f"--to {to.value}: writes {EXTENSIONS[to.value]} files, not {out.name}")
    return to.value


def _write(track, out: Path, fmt: str) -> None:
    """Save and say what was written (one line)."""
    from fsactors.sim.track_formats import save_track

    try:
        save_track(track, out, fmt)
    except OSError as e:
        _fail(f"{out}: cannot write: {e.strerror or e}")
    x, y, yaw = track.start_pose
    if fmt == "fsds":
        x = y = yaw = 0.0  # written in the start pose's frame
    typer.echo(f"{out}: {fmt}, {track.kind}, {len(track.cones_xy)} cones, start "
               f"({x:.2f}, {y:.2f}) m, {math.degrees(yaw):.1f} deg")


app = typer.Typer(help="Convert and generate track files.", no_args_is_help=True,
                  rich_markup_mode=None)


CONVERT_EXAMPLES = """Examples:

\b
  fsactors track convert fsds_track.csv track.yaml --to pacsim
  fsactors track convert track.yaml track.csv
  fsactors track convert skidpad.yaml skidpad_fsds.csv --to fsds"""
GENERATE_EXAMPLES = """Examples:

\b
  fsactors track generate --seed 5 autocross.csv
  fsactors track generate --seed 7 --kind trackdrive track.yaml --to fssim"""


@app.command(cls=PlainCommand, short_help="Convert a track file to another format.",
             epilog=CONVERT_EXAMPLES)
def convert(
    src: Path = typer.Argument(..., metavar="IN", help="a track file (any format, detected)"),
    out: Path = typer.Argument(..., metavar="OUT", help="the file to write"),
    to: Optional[Format] = typer.Option(None, metavar="FORMAT", help=FORMAT_HELP),
    kind: Optional[Kind] = typer.Option(None, metavar="KIND",
                                        help="skidpad, acceleration, autocross, trackdrive or "
                                             "custom (default: from IN's name)"),
) -> None:
    """Read IN and write it to OUT in another format (cones, colours and the start pose)."""
    from fsactors.sim.track_formats import load_track

    fmt = output_format(out, to)
    try:
        track = load_track(src, kind.value if kind else None)
    except ValueError as e:  # TrackFormatError, or a layout whose geometry cannot be derived
        _fail(f"{src}: {e}" if str(src) not in str(e) else str(e))
    _write(track, out, fmt)


@app.command(cls=PlainCommand, short_help="Write a generated circuit.", epilog=GENERATE_EXAMPLES)
def generate(
    out: Path = typer.Argument(..., metavar="OUT", help="the file to write"),
    seed: int = typer.Option(..., min=0, metavar="N", help="the layout's seed (same seed, same "
                                                          "track)"),
    kind: CircuitKind = typer.Option(CircuitKind.trackdrive, metavar="autocross|trackdrive",
                                     help="the circuit's kind"),
    to: Optional[Format] = typer.Option(None, metavar="FORMAT", help=FORMAT_HELP),
) -> None:
    """Write the generated circuit of --seed (as 'fsactors start --track generated:N' drives
    it) to OUT."""
    from fsactors.sim.tracks import generate as make

    fmt = output_format(out, to)
    _write(make(seed, kind.value), out, fmt)
