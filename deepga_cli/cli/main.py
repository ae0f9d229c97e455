"""The `deepga` command: a click group whose commands live in sibling modules.

Library errors (`deepga_cli.errors.DeepgaError`) and failed file operations
become one line on stderr and a non-zero exit, here and only here.
"""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import click

from deepga_cli import __version__
from deepga_cli.errors import DeepgaError

# click >= 8.2 raises this for a group called without a command (older ones print the help themselves)
NoArgsIsHelpError = getattr(click.exceptions, "NoArgsIsHelpError", ())


class CliError(click.ClickException):
    """One printed line, `exit_code` from the library error."""

    def __init__(self, message: str, exit_code: int = 1):
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file=None):
        click.echo(f"deepga: error: {self.message}", err=True, file=file)


def os_error_line(e: OSError) -> str:
    """A failed file operation as input, rule, actual value and fix."""
    where = e.filename or "file"
    name = Path(str(where))
    if name.name.startswith(".") and name.name.endswith(".tmp"):  # an atomic write's temporary file: its folder failed
        where = name.parent
    if e.errno == errno.ENOENT and e.filename and not name.parent.is_dir():
        return f"{name.parent}: no such folder; create it (mkdir -p {name.parent}) or choose another output path"
    if e.errno == errno.ENOSPC:
        return f"{where}: no space left on the device; free some space or choose another folder (nothing already written was lost)"
    if e.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"{where}: cannot write there ({e.strerror}); choose a folder you can write to"
    if e.errno == errno.ENOENT:
        return f"{where}: no such file or folder; check the path"
    return f"{where}: {e.strerror or e}"


class DeepgaGroup(click.Group):
    """Turns library errors and usage errors into one line and an exit code."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except NoArgsIsHelpError as e:  # `deepga` or `deepga noise` alone: the help, as asked, not an error
            click.echo(e.ctx.get_help())
            sys.exit(0)
        except click.UsageError as e:
            hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
            click.echo(f"deepga: error: {e.format_message()}{hint}", err=True)
            sys.exit(e.exit_code)
        except click.ClickException as e:
            e.show()
            sys.exit(e.exit_code)
        except (click.exceptions.Abort, KeyboardInterrupt):  # click turns Ctrl-C into Abort
            click.echo("deepga: interrupted; `deepga resume RUN` continues a training run", err=True)
            sys.exit(130)
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except DeepgaError as e:
            raise CliError(str(e), e.exit_code) from None
        except OSError as e:
            raise CliError(os_error_line(e), 1) from None


@click.group(cls=DeepgaGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="deepga")
def cli():
    """deepga: train deep networks with the genetic algorithm of Such et al. 2018.

    Genomes are tiny .dga files (seeds into a shared noise table) that decode
    bit-exactly into the full network.
    """


def _register():
    from deepga_cli.cli import eval_cmds, genome_cmds, import_cmds, report_cmds, train_cmds

    for module in (genome_cmds, train_cmds, eval_cmds, import_cmds, report_cmds):
        for command in module.COMMANDS:
            cli.add_command(command)


_register()


def main():
    """Console-script entry point."""
    cli(prog_name="deepga")
