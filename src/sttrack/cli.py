"""The ``sttrack`` command line: a thin layer that parses arguments and calls library functions.

Sub-commands live in :mod:`sttrack.commands` and are imported only when invoked, so that
``sttrack eval`` does not pay for importing torch. Errors caused by the input
(:class:`~sttrack.errors.SttrackError`) are printed as one line, with exit status 2.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from typing import Any

import click

from sttrack import __version__
from sttrack.errors import SttrackError

# name -> (module, attribute, one-line help shown by `sttrack --help`)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "simulate": ("sttrack.commands.simulate", "simulate", "Simulate a WOD-like dataset folder."),
    "stats": ("sttrack.commands.stats", "stats", "Realism statistics of a dataset folder."),
    "track": ("sttrack.commands.track", "track", "Run a tracker over a dataset folder."),
    "tune": ("sttrack.commands.tune", "tune", "Tune the Kalman-filter tracker on a split."),
    "eval": ("sttrack.commands.evaluate", "eval_command", "Evaluate tracks against labels."),
    "train": ("sttrack.commands.train", "train", "Train an STT checkpoint."),
    "demo": ("sttrack.commands.demo", "demo", "Simulate, track with every tracker, evaluate."),
    "experiment": ("sttrack.commands.experiment", "experiment", "Reproduce the paper's tables."),
    "import-waymo": ("sttrack.commands.waymo", "import_waymo", "Import Waymo Open Dataset files."),
    "export-waymo": ("sttrack.commands.waymo", "export_waymo", "Export tracks as Waymo v1 Objects."),
    "view": ("sttrack.commands.view", "view", "HTML replay and MCAP (Foxglove) of tracks."),
}


class LazyGroup(click.Group):
    """A group whose sub-commands are imported on first use; missing modules are hidden."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        """Names of the sub-commands whose module is installed."""
        return [name for name, (mod, _, _) in COMMANDS.items() if importlib.util.find_spec(mod)]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        """Imports and returns one sub-command."""
        if cmd_name not in COMMANDS:
            return None
        module_name, attr, _ = COMMANDS[cmd_name]
        if importlib.util.find_spec(module_name) is None:
            return None
        command = getattr(importlib.import_module(module_name), attr)
        assert isinstance(command, click.Command)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """Lists sub-commands from the table, without importing them."""
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sttrack")
def cli() -> None:
    """Stateful 3D multi-object tracking: STT, Kalman-filter baselines and stateful metrics."""


def main(argv: list[str] | None = None) -> Any:
    """Console entry point: runs the CLI, turning input errors into one-line messages."""
    try:
        cli.main(args=argv, prog_name="sttrack", standalone_mode=False)
        return None
    except click.exceptions.Abort:
        click.echo("sttrack: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        click.echo(f"sttrack: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except SttrackError as exc:
        click.echo(f"sttrack: error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("sttrack: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    main()
