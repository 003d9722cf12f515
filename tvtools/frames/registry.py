"""Format plugins, registered by name and imported only when used.

Input formats are recognised by their magic bytes (so stdin works), with
the file extension breaking ties (a DNG is a TIFF inside); output formats
are chosen by ``format=`` or by the destination's extension, the native
stream being the default for stdout.
"""

from __future__ import annotations

import glob
import importlib
import os
import re
from dataclasses import dataclass, field

from .errors import FormatError, UserError
from .streams import ByteSource, is_stdio

RAW_EXTENSIONS = frozenset(
    ".dng .cr2 .cr3 .crw .nef .nrw .arw .srf .sr2 .kdc .dcr .dcs .orf .rw2 .raf .pef .ptx "
    ".srw .3fr .fff .erf .mos .mef .iiq .rwl .x3f .mrw .raw".split()
)
IMAGE_EXTENSIONS = frozenset(".png .tif .tiff .jpg .jpeg .bmp .pgm .ppm .pnm .webp .exr".split())
PREFIX_BYTES = 64


@dataclass
class FormatSpec:
    name: str
    module: str  # tvtools.frames.<module>
    description: str
    extensions: tuple[str, ...] = ()
    can_read: bool = True
    can_write: bool = True
    #: how the reader takes its input: "stream" (a ByteSource, stdin works),
    #: "path" (one file), "paths" (a list of files: image/RAW sequences)
    input_kind: str = "stream"
    aliases: tuple[str, ...] = field(default_factory=tuple)

    def load(self):
        try:
            return importlib.import_module(f"tvtools.frames.{self.module}")
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise UserError(f"format {self.name} is unavailable: {exc}") from None


FORMATS: dict[str, FormatSpec] = {
    s.name: s
    for s in [
        FormatSpec("tvf", "native", "native tvtools stream (self-describing, streamable)", (".tvf",)),
        FormatSpec("y4m", "y4m", "YUV4MPEG2 (ffmpeg's pipe format)", (".y4m",)),
        FormatSpec("npz", "npzfmt", "numpy .npz archive (frames, t_start, t_end, ...)", (".npz",)),
        FormatSpec(
            "video",
            "video",
            "any video ffmpeg reads; writes MP4 (H.264) and other containers",
            (".mp4", ".mkv", ".avi", ".mov", ".webm", ".gif", ".m4v", ".mpg", ".mpeg", ".ts"),
            input_kind="path",
        ),
        FormatSpec(
            "images",
            "images",
            "image sequence (PNG/TIFF keep 16 bits; a folder, a glob or frame_%05d.png)",
            (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm"),
            input_kind="paths",
        ),
        FormatSpec(
            "raw",
            "raw",
            "camera RAW stills through rawpy/LibRaw, as a Bayer stream",
            tuple(sorted(RAW_EXTENSIONS)),
            can_write=False,
            input_kind="paths",
        ),
        FormatSpec(
            "photron",
            "photron",
            "Photron FASTCAM .cih/.cihx + .mraw recording",
            (".cih", ".cihx", ".mraw"),
            can_write=False,
            input_kind="path",
        ),
    ]
}


def get_format(name: str) -> FormatSpec:
    name = name.lower().lstrip(".")
    for spec in FORMATS.values():
        if name == spec.name or name in spec.aliases or "." + name in spec.extensions:
            return spec
    raise UserError(f"unknown format {name!r} (known: {', '.join(FORMATS)})")


def _ext(path: str) -> str:
    return os.path.splitext(str(path))[1].lower()


def sniff(prefix: bytes, path: str | None) -> str:
    """Name of the format of a stream starting with ``prefix``."""
    ext = _ext(path) if path else ""
    if prefix.startswith(b"\x89TVF"):
        return "tvf"
    if prefix.startswith(b"YUV4MPEG2"):
        return "y4m"
    if prefix.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "npz"
    if prefix.startswith(b"#Camera Information Header") or ext in (".cih", ".cihx", ".mraw"):
        return "photron"
    if ext in RAW_EXTENSIONS:
        return "raw"
    if prefix.startswith((b"\x89PNG", b"II*\x00", b"MM\x00*", b"\xff\xd8\xff", b"BM", b"P5", b"P6")):
        return "images"
    if ext in IMAGE_EXTENSIONS:
        return "images"
    if prefix.startswith(b"PIEH"):
        raise FormatError(f"{path or 'stdin'}: is a Middlebury .flo flow field, not a frame stream")
    if not prefix:
        raise FormatError(f"{path or 'stdin'}: input is empty")
    if ext in (".tvf", ".y4m"):  # named as ours, but without the magic: not a video for ffmpeg to guess at
        what = "a tvtools stream" if ext == ".tvf" else "a YUV4MPEG2 stream"
        raise FormatError(f"{path}: not {what} (bad magic bytes {prefix[:8]!r})")
    # Anything else: let ffmpeg try (it reads hundreds of containers).
    return "video"


_natural_re = re.compile(r"(\d+)")


def natural_key(s: str):
    return [int(t) if t.isdigit() else t for t in _natural_re.split(s)]


def expand_paths(source) -> list[str] | None:
    """A list of files for a sequence source (list, folder, glob, or
    printf pattern such as ``frame_%05d.png``), or None for a single file
    or stdin."""
    if isinstance(source, (list, tuple)):
        return [str(p) for p in source]
    s = str(source)
    if is_stdio(s):
        return None
    if os.path.isdir(s):
        names = [os.path.join(s, n) for n in os.listdir(s) if not n.startswith(".") and not n.endswith(".tvmeta.json")]
        files = sorted((p for p in names if os.path.isfile(p)), key=natural_key)
        if not files:
            raise UserError(f"{s}: folder holds no files")
        return files
    if re.search(r"%0?\d*d", s) and not os.path.exists(s):
        files = []
        start = 0
        while not os.path.exists(s % start) and start < 5:
            start += 1
        i = start
        while os.path.exists(s % i):
            files.append(s % i)
            i += 1
        if not files:
            raise UserError(f"{s}: no files match the pattern")
        return files
    if any(c in s for c in "*?[") and not os.path.exists(s):
        files = sorted((p for p in glob.glob(s) if not p.endswith(".tvmeta.json")), key=natural_key)
        if not files:
            raise UserError(f"{s}: no files match the pattern")
        return files
    return None


@dataclass
class Input:
    """A resolved input, handed to a reader class."""

    name: str
    path: str | None = None  # one file (None: stdin)
    paths: list[str] | None = None  # a sequence of files
    stream: ByteSource | None = None  # open byte stream, prefix peeked


def open_reader(source="-", format: str | None = None, **options):
    """Open any supported input and return its reader.

    Parameters
    ----------
    source : str, path, list of paths
        ``"-"`` for stdin, a file, a folder of images or RAW files, a glob,
        a printf pattern (``frame_%05d.png``) or a list of files.
    format : str, optional
        Force a format by name (see :data:`FORMATS`); default: detected.
    **options
        Passed to the reader (e.g. ``fps=`` to re-time video).
    """
    paths = expand_paths(source)
    if paths is not None:
        first = paths[0]
        src = ByteSource.open(first)
        try:
            name = format and get_format(format).name or sniff(src.peek(PREFIX_BYTES), first)
        finally:
            src.close()
        spec = FORMATS[name]
        if spec.input_kind != "paths":
            if len(paths) != 1:
                raise UserError(f"{name} input takes one file, got {len(paths)}")
            return open_reader(paths[0], format=name, **options)
        reader = spec.load().Reader(Input(name=str(source) if not isinstance(source, list) else first, paths=paths), **options)
        reader.format_name = name
        return reader

    path = None if is_stdio(source) else str(source)
    src = ByteSource.open(source)
    try:
        name = get_format(format).name if format else sniff(src.peek(PREFIX_BYTES), path)
        spec = FORMATS[name]
        if not spec.can_read:
            raise UserError(f"format {name} cannot be read")
        inp = Input(name=src.name, path=path, stream=src)
        if spec.input_kind == "paths":
            if path is None:
                raise UserError(f"{name} input cannot come from stdin; give a file or folder")
            inp.paths = [path]
        reader = spec.load().Reader(inp, **options)
    except BaseException:
        src.close()
        raise
    reader.format_name = name
    return reader


def output_format(dest, format: str | None) -> FormatSpec:
    """The format spec for writing to ``dest``."""
    if format:
        spec = get_format(format)
    elif is_stdio(dest):
        spec = FORMATS["tvf"]
    else:
        d = str(dest)
        ext = _ext(d.replace("%", "")) if "%" in d else _ext(d)
        if d.endswith(os.sep) or (os.path.isdir(d) and not ext):
            spec = FORMATS["images"]
        elif not ext:
            raise UserError(f"{d}: cannot tell the output format from the name; use --format")
        else:
            spec = get_format(ext)
    if not spec.can_write:
        raise UserError(f"format {spec.name} is read-only")
    return spec


def open_writer(dest, header, format: str | None = None, **options):
    """Open a writer for ``dest`` (``"-"``: stdout) with stream ``header``."""
    spec = output_format(dest, format)
    if format and spec.name == "images":
        options.setdefault("format", format)
    elif format and spec.name == "video" and get_format(format).name == "video" and format != "video":
        options.setdefault("container", format.lower().lstrip("."))
    writer = spec.load().Writer(dest, header, **options)
    writer.format_name = spec.name
    return writer
