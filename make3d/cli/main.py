"""The ``make3d`` command group.

Subcommands live in their own modules and are imported only when run, so
``make3d --help`` stays fast. Other packages can add commands through the
``make3d.commands`` entry-point group.
"""

import importlib
import logging
import sys
import warnings
from importlib.metadata import entry_points

import click

from make3d import __version__
from make3d.errors import KernelsNotBuilt

#: name -> "module:function" of the built-in subcommands.
COMMANDS = {
    "depth": "make3d.cli.depth:depth",
    "train": "make3d.cli.train:train",
    "eval": "make3d.cli.evaluate:evaluate",
    "synth": "make3d.cli.synth:synth",
    "stereo": "make3d.cli.stereo:stereo",
    "mesh": "make3d.cli.mesh:mesh",
}
_HELP = {
    "depth": "Metric depth maps from single photos (Make3D's plane MRF).",
    "train": "Train a depth model on photos with true depth.",
    "eval": "Depth errors of a model on a dataset with true depth.",
    "synth": "Render simulated photos with exact depth (pybullet worlds).",
    "stereo": "Depth of a rectified stereo pair, improved with monocular cues.",
    "mesh": "Textured 3D models (glb, gltf, obj, ply, wrl) from photos or plane files.",
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use."""

    def list_commands(self, ctx):
        extra = [ep.name for ep in entry_points(group="make3d.commands")]
        return sorted(set(COMMANDS) | set(extra))

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None:
            for ep in entry_points(group="make3d.commands"):
                if ep.name == name:
                    return ep.load()
            return None
        from make3d.cli._startup import defer_numpy_tools

        defer_numpy_tools()
        module, attr = target.split(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except KernelsNotBuilt as e:  # a source checkout without its build: one line
            click.echo(f"make3d: error: {e}", err=True)
            ctx.exit(1)

    def invoke(self, ctx):
        """Run the command; Ctrl-C or SIGTERM ends it with one line (exit 130 or 143)."""
        from make3d.workers import Interrupted

        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:  # the with-blocks on the way out have cleaned up
            code = exc.exit_code if isinstance(exc, Interrupted) else 130
            click.echo("make3d: interrupted" if code == 130 else "make3d: terminated",
                       err=True)
            ctx.exit(code)

    def main(self, *args, **kwargs):
        """As click's, but a usage error is one line on stderr (exit 2), naming the help."""
        from make3d.workers import install_signal_handlers

        with install_signal_handlers():
            return self._main(*args, **kwargs)

    def _main(self, *args, **kwargs):
        """click's main without its standalone handling, which this replaces."""
        if kwargs.get("standalone_mode", True) is False:
            return super().main(*args, **kwargs)
        try:
            rv = super().main(*args, **{**kwargs, "standalone_mode": False})
        except click.exceptions.NoArgsIsHelpError as exc:
            click.echo(exc.ctx.get_help() if exc.ctx else str(exc), err=True)
            sys.exit(2)
        except click.UsageError as exc:
            hint = ""
            if exc.ctx is not None:
                hint = f" (see '{exc.ctx.command_path} --help')"
            click.echo(f"make3d: error: {exc.format_message()}{hint}", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("make3d: interrupted", err=True)
            sys.exit(130)
        # without standalone mode click returns ctx.exit()'s code instead of exiting
        sys.exit(rv if isinstance(rv, int) else 0)

    def format_commands(self, ctx, formatter):
        rows = [(name, _HELP.get(name, "")) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="make3d")
@click.option("-v", "--verbose", count=True,
              help="More output on stderr: -v the time of each stage, -vv debug log "
                   "lines too.")
@click.option("-q", "--quiet", count=True, help="Less output on stderr (repeatable).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Random seed: the same seed gives the same output.")
@click.pass_context
def cli(ctx, verbose, quiet, seed):
    """make3d: metric depth and 3D models from ordinary photographs.

    \b
    Examples:
      make3d depth examples/*.jpg --out out/
      make3d train rgbd:../shared/data/rgbd --out model.npz
      make3d eval middlebury:../shared/data/stereo/middlebury2014Q
    """
    verbosity = verbose - quiet
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LogFormat(verbosity))
    logging.basicConfig(level=max(10, 30 - 10 * verbosity), handlers=[handler])
    ctx.ensure_object(dict)
    ctx.obj["verbosity"] = verbosity
    ctx.obj["seed"] = seed
    # a user warning is one stderr line, as the commands' own; restored after the command
    ctx.with_resource(warnings.catch_warnings())
    warnings.simplefilter("default", UserWarning)   # shown, not raised (whatever the caller set)
    warnings.showwarning = _show_warning


class _LogFormat(logging.Formatter):
    """Library warnings read as the commands' own (``make3d: warning: ...``); with ``-v``
    and in debug or info records, the level and the module are given instead."""

    def __init__(self, verbosity):
        super().__init__("%(levelname)s %(name)s: %(message)s")
        self.plain = verbosity <= 0

    def format(self, record):
        if self.plain and record.levelno >= logging.WARNING:
            kind = "warning" if record.levelno == logging.WARNING else "error"
            return f"make3d: {kind}: {' '.join(record.getMessage().split())}"
        return super().format(record)


def _show_warning(message, category, filename, lineno, file=None, line=None,
                  _default=warnings.showwarning):
    """``warnings.showwarning`` of a command: UserWarnings as one ``make3d: warning:`` line."""
    if issubclass(category, UserWarning):
        click.echo(f"make3d: warning: {' '.join(str(message).split())}", err=True)
    else:
        _default(message, category, filename, lineno, file, line)


def main():
    """Entry point for ``python -m make3d``."""
    cli(prog_name="make3d")
