"""Byte streams under the readers and writers: files, stdin/stdout, pipes.

Readers need to peek at the first bytes of a stream (format detection by
magic bytes) without seeking, because stdin may be a pipe. ``ByteSource``
keeps the peeked prefix and then reads straight into caller-provided
buffers (``readinto``), so a frame payload goes from the kernel into its
numpy array with no intermediate copy.

Pipes: Linux's default 64 KiB pipe buffer caps two Python processes at
~900 MPixel-frames/s; enlarging it with ``F_SETPIPE_SZ`` (up to
``/proc/sys/fs/pipe-max-size``, 1 MiB by default) roughly triples that, so
both ends of our streams ask for it where the OS allows.

A reader of a pipe first moves what the pipe holds into a private pipe of
its own with ``splice`` (page references, no copy: ``_PipeStage``) and
copies the samples out of that. The kernel holds a pipe's lock while either
end copies, so a writer and a reader of one pipe take strict turns; staged,
the writer refills the shared pipe while the reader copies (figures:
docs/PREFILTER.md, section 6; ``TVTOOLS_PIPE_STAGE=0`` reads directly).
"""

from __future__ import annotations

import io
import os
import stat
import sys
import weakref
from typing import BinaryIO

from .errors import TruncatedError, UserError

F_SETPIPE_SZ = 1031  # Linux fcntl command (not exported by Python's fcntl on all versions)
PIPE_SIZE = 1 << 20


def enlarge_pipe(fd: int, size: int = PIPE_SIZE) -> int | None:
    """Grow the kernel buffer of pipe ``fd`` to ``size`` bytes (or the
    system maximum). Returns the new size, or None where not possible."""
    try:
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return None
        import fcntl

        try:
            with open("/proc/sys/fs/pipe-max-size") as f:
                limit = int(f.read())
        except (OSError, ValueError):
            limit = size
        return fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", F_SETPIPE_SZ), min(size, limit))
    except (OSError, ImportError, AttributeError, ValueError):
        return None


class _PipeStage:
    """Reads of a pipe through a private pipe: ``splice`` moves what the source holds (up to our pipe's
    capacity) by page reference, then ``readv`` copies out of our pipe, which no other process touches.

    Why: Linux holds a pipe's mutex while either end copies, so the producer's copy in and the reader's copy
    out of a shared pipe never overlap, and with the pipe about a frame large the two processes alternate
    (a 1 MPixel frame fills a 1 MiB pipe). The splice holds the shared pipe's lock for microseconds, and the
    producer writes the next frame while we copy this one. Reads return as soon as the source has anything,
    as a plain ``readv`` would (a live camera's frames are not held back). A writer that ``vmsplice``s
    memory it later reuses would change what we read, as for any splicing reader (``pv``): not tvtools'
    writers, which copy."""

    def __init__(self, fd: int):
        self.src = fd
        self.r, self.w = os.pipe()
        self._fin = weakref.finalize(self, _close_fds, self.r, self.w)  # a source dropped unclosed
        self.cap = enlarge_pipe(self.w) or (64 << 10)
        self.held = 0  # bytes in our pipe
        self.eof = False

    def readv(self, views) -> int:
        """``os.readv(src, views)``, through our pipe: blocks until the source has data; 0 at its end."""
        if not self.held:
            if self.eof:
                return 0
            while True:
                try:
                    n = os.splice(self.src, self.w, self.cap)
                    break
                except InterruptedError:  # pragma: no cover - PEP 475 retries already
                    continue
                except BlockingIOError:  # a descriptor a parent made non-blocking: wait for data
                    import select

                    select.select([self.src], [], [])
            if not n:
                self.eof = True
                return 0
            self.held = n
        r = os.readv(self.r, views)  # never blocks: our pipe holds `held` bytes
        self.held -= r
        return r

    def close(self) -> None:
        self._fin()


def _close_fds(*fds: int) -> None:
    for fd in fds:
        try:
            os.close(fd)
        except OSError:  # pragma: no cover
            pass


def _stage_for(fd: int) -> _PipeStage | None:
    """A stage for reading ``fd`` if it is a pipe and splice works here (``TVTOOLS_PIPE_STAGE=0``: never)."""
    if os.environ.get("TVTOOLS_PIPE_STAGE", "1") == "0" or not hasattr(os, "splice"):
        return None
    try:
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return None
        stage = _PipeStage(fd)
    except OSError:
        return None
    try:  # a zero-length splice checks the pair is spliceable (seccomp, exotic kernels) without moving data
        os.splice(fd, stage.w, 0)
    except OSError:
        stage.close()
        return None
    return stage


def _advance(views: list[memoryview], n: int) -> list[memoryview]:
    """``views`` with their first ``n`` bytes taken off, the emptied ones dropped (what a short ``readv`` or
    ``writev`` of ``n`` bytes leaves to do)."""
    rest = [v for v in views if len(v)]
    i = 0
    while i < len(rest) and n >= len(rest[i]):
        n -= len(rest[i])
        i += 1
    rest = rest[i:]
    if n:
        rest[0] = rest[0][n:]
    return rest


def is_stdio(path) -> bool:
    return path is None or path == "-"


class ByteSource:
    """A readable byte stream with a peekable prefix.

    ``name`` is what error messages call it ("stdin" or the path). ``pipe_stage``: if ``raw`` is a pipe,
    read it through a private one (``_PipeStage``; what :meth:`open` does for stdin). Bytes the stage has
    taken from the pipe and we have not yet read are gone with this source: a process reading the same pipe
    after us starts further on (as after any buffered reader).
    """

    def __init__(self, raw: BinaryIO, name: str, owns: bool, pipe_stage: bool = False):
        self._raw = raw
        self.name = name
        self._owns = owns
        self._prefix = b""
        self.offset = 0  # bytes consumed so far (for error messages)
        self.seekable_path: str | None = None
        try:
            self._fd = raw.fileno()
        except (AttributeError, OSError, ValueError):
            self._fd = None
        self._stage = _stage_for(self._fd) if pipe_stage and self._fd is not None else None

    @classmethod
    def open(cls, path) -> ByteSource:
        if is_stdio(path):
            fd = sys.stdin.fileno() if sys.stdin is not None else None
            if fd is None:
                raise UserError("no standard input to read from")
            enlarge_pipe(fd)
            # An unbuffered FileIO: readinto() goes straight to the kernel.
            raw = io.FileIO(fd, "rb", closefd=False)
            return cls(raw, "stdin", owns=False, pipe_stage=True)
        try:
            raw = open(path, "rb", buffering=0)
        except FileNotFoundError:
            raise UserError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise UserError(f"{path}: is a directory") from None
        except OSError as exc:
            raise UserError(f"{path}: cannot open ({exc.strerror})") from None
        src = cls(raw, str(path), owns=True)
        src.seekable_path = str(path)
        return src

    def peek(self, n: int) -> bytes:
        """Up to ``n`` bytes from the current position, not consumed
        (fewer only at end of stream)."""
        while len(self._prefix) < n:
            buf = bytearray(n - len(self._prefix))
            got = self._read_some(memoryview(buf))
            if not got:
                break
            self._prefix += buf[:got]
        return self._prefix[:n]

    def _read_some(self, mv) -> int:
        """One read from the stream (the stage, else the raw file) into ``mv``: what is there, 0 at EOF."""
        return self._stage.readv([mv]) if self._stage is not None else (self._raw.readinto(mv) or 0)

    def readinto(self, buf) -> int:
        """Fill ``buf`` completely; returns bytes read (< len only at EOF)."""
        return self.readinto_some(buf, memoryview(buf).nbytes)

    def _from_prefix(self, mv) -> int:
        k = min(len(mv), len(self._prefix))
        mv[:k] = self._prefix[:k]
        self._prefix = self._prefix[k:]
        return k

    def readinto_some(self, buf, need: int) -> int:
        """Read at least ``need`` bytes into ``buf`` (fewer only at EOF), and whatever more is already
        there, up to ``len(buf)``: each system call takes what the kernel has, so a pipe never blocks for
        the bytes beyond ``need``. Returns the count."""
        mv = memoryview(buf).cast("B")
        got = self._from_prefix(mv) if self._prefix else 0
        while got < need:
            try:
                r = self._read_some(mv[got:])
            except InterruptedError:  # pragma: no cover - PEP 475 retries already
                continue
            if not r:
                break
            got += r
        self.offset += got
        return got

    def readv_some(self, bufs, need: int) -> int:
        """:meth:`readinto_some` over several buffers in turn (``readv``: a frame's samples and the next
        record's header in one system call when the header is already in the pipe)."""
        rest = _advance([memoryview(b).cast("B") for b in bufs], 0)
        fd = self._fd
        got = 0
        while got < need and rest:
            if self._prefix:
                r = self._from_prefix(rest[0])
            elif self._stage is not None:
                r = self._stage.readv(rest)
            elif fd is not None:
                try:
                    r = os.readv(fd, rest)
                except InterruptedError:  # pragma: no cover - PEP 475 retries already
                    continue
            else:
                r = self._raw.readinto(rest[0])
            if not r:
                break
            got += r
            rest = _advance(rest, r)
        self.offset += got
        return got

    def read(self, n: int) -> bytes:
        """Read up to ``n`` bytes (fewer only at EOF)."""
        buf = bytearray(n)
        got = self.readinto(buf)
        return bytes(buf[:got])

    def read_exact(self, n: int, what: str) -> bytes:
        """Read exactly ``n`` bytes or raise :class:`TruncatedError`."""
        data = self.read(n)
        if len(data) != n:
            raise TruncatedError(f"{self.name}: input ends inside {what} ({len(data)} of {n} bytes)")
        return data

    def readinto_exact(self, buf, what: str) -> None:
        n = memoryview(buf).nbytes
        got = self.readinto(buf)
        if got != n:
            raise TruncatedError(f"{self.name}: input ends inside {what} ({got} of {n} bytes)")

    def readline(self, limit: int, what: str) -> bytes:
        """Read up to and including ``\\n``; raise if none within ``limit``."""
        out = bytearray()
        while True:
            c = self.peek(1)
            if not c:
                raise TruncatedError(f"{self.name}: input ends inside {what}")
            k = min(limit + 1 - len(out), 4096)
            chunk = self.peek(k)
            nl = chunk.find(b"\n")
            if nl >= 0:
                out += self.read(nl + 1)
                return bytes(out)
            out += self.read(len(chunk))
            if len(out) > limit:
                from .errors import FormatError

                raise FormatError(f"{self.name}: {what} is longer than {limit} bytes")

    def at_eof(self) -> bool:
        return not self.peek(1)

    def close(self) -> None:
        if self._stage is not None:
            self._stage.close()
            self._stage = None
        if self._owns:
            self._raw.close()


def is_special_file(path) -> bool:
    """True when ``path`` exists and is not a regular file (``/dev/null``, a
    named pipe, a device): writers put their bytes there directly, since the
    usual write-to-a-temporary-name-then-rename would replace it with a
    regular file."""
    try:
        return not stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False  # absent (or unreadable: the open says so)


class ByteSink:
    """A writable byte stream: a file (written atomically: to a temporary
    name, renamed on a clean close) or stdout. A path that exists and is not
    a regular file (``/dev/null``, a named pipe, a device) is written in
    place: renaming a temporary file onto it would replace it with a
    regular file (``-o /dev/null`` once turned the machine's ``/dev/null``
    into one)."""

    def __init__(self, path):
        self.name = "stdout" if is_stdio(path) else str(path)
        self._final = None
        if is_stdio(path):
            fd = sys.stdout.fileno()
            enlarge_pipe(fd)
            sys.stdout.flush()
            self._f = io.FileIO(fd, "wb", closefd=False)
            self._owns = False
        else:
            path = str(path)
            if is_special_file(path):
                try:
                    self._f = open(path, "wb", buffering=0)
                except OSError as exc:
                    raise UserError(f"{path}: cannot write ({exc.strerror})") from None
                self._owns = True
                return
            self._final = path
            tmp = os.path.join(os.path.dirname(path) or ".", f".{os.path.basename(path)}.part{os.getpid()}")
            try:
                self._f = open(tmp, "wb", buffering=0)
            except OSError as exc:
                raise UserError(f"{path}: cannot write ({exc.strerror})") from None
            self._tmp = tmp
            self._owns = True

    def write(self, data) -> None:
        mv = memoryview(data).cast("B")
        while mv:
            n = self._f.write(mv)
            if n is None:  # pragma: no cover - non-blocking fd
                continue
            mv = mv[n:]

    def write_parts(self, parts) -> None:
        """Write several buffers as one ``writev`` (a frame's record header and its samples): one system
        call a record instead of two, and a reader blocked on a pipe is woken once, when the whole record
        is in, rather than first for its 56-byte header. (End to end through tv-prefilter no difference was
        measurable: docs/BENCHMARKS.md, session 9.)"""
        rest = _advance([memoryview(p).cast("B") for p in parts], 0)
        fd = self._f.fileno()
        while rest:
            try:
                n = os.writev(fd, rest)
            except BlockingIOError:  # a descriptor a parent made non-blocking: wait until it takes more
                import select

                select.select([], [fd], [])
                continue
            rest = _advance(rest, n)

    def flush(self) -> None:
        pass  # unbuffered

    def close(self, ok: bool = True) -> None:
        """Finish the stream. For files, ``ok=False`` still keeps what was
        written (frames already produced are never lost) under the final
        name."""
        if self._owns:
            self._f.close()
            if self._final is not None:
                os.replace(self._tmp, self._final)
