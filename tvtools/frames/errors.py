"""Exceptions of the frame library.

Every problem caused by what the user gave us (a file, a stream, an option)
is a :class:`UserError`: the CLI layer prints its message as one line on
stderr and exits with status 2, without a traceback unless ``--debug``.
Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input or options (exit status 2)."""


class FormatError(UserError):
    """A stream or file that does not follow its format (bad magic, corrupt or
    truncated data, a header that would need absurd memory...)."""


class TruncatedError(FormatError):
    """The input ended inside a header or a frame."""


class StreamMismatchError(UserError):
    """Two inputs, or an input and a writer, disagree on size, type or rate."""


class NonFiniteError(UserError):
    """A float frame holds NaN or Inf samples (see ``docs/FORMAT.md``)."""


class TimestampError(UserError):
    """Exposure windows that go backwards or end before they start."""


class MissingDependencyError(UserError):
    """An optional extra (harvesters, matplotlib, ...) is not installed."""
