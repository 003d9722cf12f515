"""What every command shares: options, error reporting, exit codes, pipes.

Exit status (documented in ``man/tvtools.7``):

    0    success
    1    an internal error (a bug: the traceback is printed)
    2    a user error: bad input, bad option; one line on stderr
    130  interrupted (Ctrl-C); the output was finished cleanly first
    141  the downstream pipe closed (``| head``); quiet, like SIGPIPE

Frames already produced are never lost: writers are unbuffered, and on a
user error the output is closed *without* its end record, so a downstream
tvtools reader processes every frame it got and then reports the
truncation, while Ctrl-C finishes the stream with its end record.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import traceback

import click

from tvtools import __version__
from tvtools.frames.errors import UserError

EXIT_OK, EXIT_BUG, EXIT_USAGE, EXIT_INTERRUPT, EXIT_PIPE = 0, 1, 2, 130, 141

_state = {"quiet": False, "debug": False, "prog": "tvtools"}


def log(msg: str) -> None:
    """An informational line on stderr (silenced by ``--quiet``)."""
    if not _state["quiet"]:
        click.echo(f"{_state['prog']}: {msg}", err=True)


def warn(msg: str) -> None:
    """A warning on stderr (also silenced by ``--quiet``)."""
    if not _state["quiet"]:
        click.echo(f"{_state['prog']}: warning: {msg}", err=True)


def _silence_stdout() -> None:
    # After EPIPE, Python's final flush of stdout would print another error.
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _fail(prog: str, message: str) -> None:
    click.echo(f"{prog}: {message}", err=True)


class _PipeClosed(Exception):
    """EPIPE, carried past click (which would turn it into exit status 1)."""


def _guard_pipe(cmd: click.Command) -> None:
    for sub in getattr(cmd, "commands", {}).values():  # groups: every subcommand too
        _guard_pipe(sub)
    callback = cmd.callback
    if callback is None or getattr(callback, "_pipe_guarded", False):
        return

    @functools.wraps(callback)
    def guarded(*args, **kwargs):
        try:
            return callback(*args, **kwargs)
        except BrokenPipeError:
            raise _PipeClosed() from None

    guarded._pipe_guarded = True
    cmd.callback = guarded


def run(cmd: click.Command, prog: str, argv: list[str] | None = None) -> int:
    """Run a click command with tvtools' error handling; returns the exit
    status (the console-script entry points ``sys.exit`` with it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    _state.update(prog=prog, debug="--debug" in argv, quiet="--quiet" in argv or "-q" in argv)
    _guard_pipe(cmd)
    from tvtools.openmp import quiet_spin

    quiet_spin()  # before any parallel kernel starts OpenMP's threads (tvtools/openmp.py)
    if not _state["debug"]:  # library warnings (warnings.warn) as the command's own one-line warnings
        import warnings

        warnings.showwarning = lambda message, *args, **kw: warn(str(message))
    try:
        cmd.main(args=argv, prog_name=prog, standalone_mode=False)
        return EXIT_OK
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.NoArgsIsHelpError as exc:  # pragma: no cover - click >= 8.2
        click.echo(exc.ctx.get_help() if exc.ctx else str(exc), err=True)
        return EXIT_USAGE
    except click.ClickException as exc:
        if _state["debug"]:
            traceback.print_exc()
        hint = " (see --help)" if isinstance(exc, click.UsageError) else ""
        _fail(prog, exc.format_message() + hint)
        return EXIT_USAGE
    except click.Abort:
        return EXIT_INTERRUPT
    except KeyboardInterrupt:
        return EXIT_INTERRUPT
    except (BrokenPipeError, _PipeClosed):
        _silence_stdout()
        return EXIT_PIPE
    except UserError as exc:
        if _state["debug"]:
            traceback.print_exc()
        _fail(prog, str(exc))
        return EXIT_USAGE
    except MemoryError:
        if _state["debug"]:
            traceback.print_exc()
        _fail(prog, "out of memory")
        return EXIT_USAGE


def entry_point(cmd: click.Command, prog: str):
    """A console-script function for ``cmd``."""

    @functools.wraps(cmd.callback)
    def main() -> None:
        sys.exit(run(cmd, prog))

    return main


# -- shared options ---------------------------------------------------------

def common_options(f):
    """``--quiet``, ``--debug``, ``--version`` (every command)."""
    f = click.option("-q", "--quiet", is_flag=True, help="Print no informational lines or warnings.")(f)
    f = click.option("--debug", is_flag=True, help="Show the Python traceback of errors.")(f)
    f = click.version_option(__version__, "--version", prog_name="tvtools", message="%(prog)s %(version)s")(f)
    return f


def input_option(f):
    return click.option(
        "-i", "--input", "input_", default="-", show_default=True, metavar="IN",
        help="Input file, folder or pattern; - is stdin. Format detected by magic bytes.",
    )(f)


def output_options(f):
    f = click.option("-o", "--output", default="-", show_default=True, metavar="OUT",
                     help="Output file or pattern; - is stdout (native .tvf stream).")(f)
    f = click.option("--format", "format_", default=None, metavar="NAME",
                     help="Output format (tvf, y4m, npz, video, images); default from OUT's extension.")(f)
    return f


@contextlib.contextmanager
def output_stream(dest, header, format: str | None = None, **options):
    """Open a writer; finish it cleanly on success or Ctrl-C, close it
    without an end record on an error (downstream sees the truncation)."""
    from tvtools.frames import open_writer

    writer = open_writer(dest, header, format=format, **options)
    try:
        yield writer
    except (KeyboardInterrupt, click.Abort):
        with contextlib.suppress(Exception):
            writer.close()
        raise
    except BrokenPipeError:
        raise
    except BaseException:
        abort = getattr(writer, "abort", None)
        with contextlib.suppress(Exception):
            (abort or writer.close)()
        raise
    else:
        writer.close()


class StopAtError:
    """A frame reader whose first user error (a truncated or corrupt
    stream, a refused NaN frame, times out of order...) ends its frames
    the way a clean end would; :meth:`raise_error` raises it afterwards.

    A tool that holds a window of frames (a kernel, a DFT window, a
    frame time of N cameras) reads through it, finishes every output the
    good frames determine, then calls ``raise_error()``: the output of a
    stream that goes bad after N frames is the output of those N frames,
    followed by the error (exit 2, no end record). Everything else
    (``header``, ``n_frames``, ``close``...) is the wrapped reader's."""

    def __init__(self, reader):
        self._reader = reader
        self.error: UserError | None = None

    def read(self, out=None):
        if self.error is not None:
            return None
        try:
            return self._reader.read(out=out)
        except UserError as exc:
            self.error = exc
            return None

    def __iter__(self):
        while (f := self.read()) is not None:
            yield f

    def raise_error(self) -> None:
        if self.error is not None:
            raise self.error

    def __getattr__(self, name):
        return getattr(self._reader, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._reader.close()


def stdout_is_terminal_for_frames(dest) -> None:
    """Refuse to spray binary frames onto a terminal."""
    if dest in (None, "-") and sys.stdout.isatty():
        raise UserError("refusing to write binary frames to a terminal; use -o FILE or a pipe")


def parse_duration(text: str | None) -> float | None:
    """``"1.9ms"``, ``"250us"``, ``"0.01s"`` or ``"0.01"`` -> seconds."""
    if text is None:
        return None
    t = text.strip().lower()
    for suffix, factor in (("ms", 1e-3), ("us", 1e-6), ("µs", 1e-6), ("ns", 1e-9), ("s", 1.0)):
        if t.endswith(suffix):
            t, f = t[: -len(suffix)], factor
            break
    else:
        f = 1.0
    try:
        v = float(t) * f
    except ValueError:
        raise UserError(f"{text!r} is not a duration (e.g. 1.9ms, 250us, 0.01s)") from None
    if not v >= 0 or v == float("inf"):
        raise UserError(f"duration {text!r} must be a finite non-negative number")
    return v
