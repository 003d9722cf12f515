"""Image sequences (and single images): PNG, TIFF, JPEG, BMP, PGM/PPM.

A sequence is a list of files (a folder, a glob or a printf pattern such as
``frame_%05d.png``, expanded by the registry), one frame per file, every
file of the first one's size and sample type. 8- and 16-bit samples are
kept exactly, float32 TIFF too; alpha channels are dropped (with a
warning), palettes become RGB.

Which library decodes/encodes what (each the one that keeps every bit):

* TIFF: tifffile (any layout, uint8/uint16/float32). TIFFs compressed with a
  codec tifffile lacks without the optional ``imagecodecs`` (LZW, PackBits,
  JPEG) are decoded by ffmpeg's TIFF decoder instead.
* 16-bit colour PNG and PPM: ffmpeg (``rgb48``), one short process per
  file (~15 ms): Pillow reduces them to 8 bits, and imageio's FreeImage
  plugin needs a binary download.
* everything else (8-bit images of any kind, 16-bit grey PNG/PGM): Pillow,
  called directly rather than through imageio's pillow plugin because the
  image's mode decides the conversions below.

Timing and metadata: the writer puts a sidecar JSON next to the images
(``frame_.tvmeta.json`` for ``frame_%06d.png``) holding the stream header and
every frame's metadata, so a PNG/TIFF round trip loses nothing; the reader
uses it when present. Without one, frames are regular at ``fps=`` or, with
no rate known, ``t_start = index`` seconds (``metadata["timing"]``).
Schema in ``docs/FORMAT.md`` (images section).
"""

from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import warnings

import numpy as np

from .base import FrameReader, FrameWriter
from .errors import FormatError, StreamMismatchError, UserError
from .model import FrameMeta, StreamHeader
from .streams import is_special_file, is_stdio

SIDECAR_SUFFIX = ".tvmeta.json"
SIDECAR_FORMAT = "tvtools-images"
SIDECAR_VERSION = 1
DEFAULT_PATTERN = "frame_%06d"
_FIELD = re.compile(r"%(0?\d*)d")

# image type -> canonical extension
IMAGE_TYPES = {
    "png": ".png",
    "tif": ".tif",
    "tiff": ".tif",
    "jpg": ".jpg",
    "jpeg": ".jpg",
    "bmp": ".bmp",
    "pgm": ".pgm",
    "ppm": ".ppm",
}


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


# -- decoding -------------------------------------------------------------------


def _pnm_header(head: bytes) -> tuple[str, int, int, int] | None:
    """(magic, width, height, maxval) of a binary PGM/PPM, comments allowed."""
    tokens, i = [], 2
    while len(tokens) < 3 and i < len(head):
        c = head[i : i + 1]
        if c == b"#":
            j = head.find(b"\n", i)
            i = len(head) if j < 0 else j + 1
        elif c.isspace():
            i += 1
        else:
            j = i
            while j < len(head) and not head[j : j + 1].isspace() and head[j : j + 1] != b"#":
                j += 1
            tokens.append(head[i:j])
            i = j
    if len(tokens) < 3 or not all(t.isdigit() for t in tokens):
        return None
    return head[:2].decode(), int(tokens[0]), int(tokens[1]), int(tokens[2])


def _ffmpeg_decode(path: str, pix_fmt: str, width: int, height: int) -> np.ndarray:
    """Decode one image with ffmpeg to raw ``pix_fmt`` samples (bit-exact)."""
    cmd = [_ffmpeg(), "-hide_banner", "-nostdin", "-v", "error", "-f", "image2", "-pattern_type", "none"]
    cmd += ["-i", "file:" + path, "-frames:v", "1", "-f", "rawvideo", "-pix_fmt", pix_fmt, "pipe:1"]
    p = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, timeout=120)
    dtype = np.dtype("<f4" if "f32" in pix_fmt else "<u2" if "16" in pix_fmt or "48" in pix_fmt else "u1")
    planes = 3 if pix_fmt in ("rgb24", "rgb48le", "gbrpf32le") else 1
    n = width * height * planes * dtype.itemsize
    if p.returncode != 0 or len(p.stdout) != n:
        msg = p.stderr.decode("utf-8", "replace").strip().splitlines()
        raise FormatError(f"{path}: cannot decode the image ({msg[-1] if msg else 'ffmpeg failed'})")
    a = np.frombuffer(p.stdout, dtype)
    if pix_fmt == "gbrpf32le":  # planar G, B, R
        g, b, r = a.reshape(3, height, width)
        return np.stack([r, g, b], axis=-1)
    a = a.astype(dtype.newbyteorder("="), copy=True)
    return a.reshape((height, width, 3) if planes == 3 else (height, width))


def _read_tiff(path: str, notes: set[str]) -> np.ndarray:
    import tifffile

    with tifffile.TiffFile(path) as tf:
        if len(tf.pages) > 1:
            notes.add("pages")
        page = tf.pages[0]
        photometric = int(page.photometric)  # 0 min-is-white, 1 min-is-black, 2 RGB, 3 palette
        try:
            a = page.asarray()
        except (ValueError, KeyError) as exc:
            if "imagecodecs" not in str(exc):
                raise FormatError(f"{path}: unreadable TIFF ({exc})") from None
            # LZW/PackBits/JPEG without imagecodecs: ffmpeg decodes these.
            colour = photometric in (2, 3, 6) or page.samplesperpixel >= 3
            if page.sampleformat == 3:
                fmt = "gbrpf32le" if colour else "grayf32le"
            elif page.bitspersample > 8 and photometric != 3:
                fmt = "rgb48le" if colour else "gray16le"
            else:
                fmt = "rgb24" if colour else "gray"
            if page.extrasamples:
                notes.add("alpha")
            return _ffmpeg_decode(path, fmt, page.imagewidth, page.imagelength)
        axes = page.axes
        colormap = page.colormap if photometric == 3 else None
    if a.ndim == 3 and axes.startswith("S"):  # planar configuration: (S, H, W)
        a = np.moveaxis(a, 0, -1)
    if colormap is not None:
        cmap = np.asarray(colormap)
        if cmap.max() > 255:
            cmap = cmap >> 8  # TIFF palettes are 16-bit
        a = np.moveaxis(cmap.astype(np.uint8)[:, a], 0, -1)
        notes.add("palette")
    if a.ndim == 3 and a.shape[2] not in (1, 3):
        notes.add("alpha")  # extra samples: keep the colour (or grey) ones
        a = a[..., :3] if a.shape[2] >= 3 else a[..., :1]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2 and a.ndim != 3:
        raise FormatError(f"{path}: TIFF page of shape {a.shape} is not an image")
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    elif a.dtype in (np.float16, np.float64):
        a = a.astype(np.float32)
        notes.add("float")
    if a.dtype not in (np.uint8, np.uint16, np.float32):
        raise FormatError(f"{path}: TIFF samples of type {a.dtype} are not supported (uint8, uint16, float32)")
    if photometric == 0 and a.dtype != np.float32:
        a = np.iinfo(a.dtype).max - a  # min-is-white
    return np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("="))


def _read_pillow(path: str, notes: set[str]) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        im = Image.open(path)
    except (UnidentifiedImageError, OSError) as exc:
        raise FormatError(f"{path}: not a readable image ({exc})") from None
    with im:
        mode = im.mode
        if mode in ("P", "PA"):
            notes.add("palette")
            im = im.convert("RGBA" if mode == "PA" or "transparency" in im.info else "RGB")
        elif mode == "1":
            im = im.convert("L")
        elif mode in ("CMYK", "YCbCr", "LAB", "HSV", "RGBX", "RGBa"):
            im = im.convert("RGB")
        elif mode == "La":
            im = im.convert("LA")
        try:
            a = np.array(im)
        except OSError as exc:
            raise FormatError(f"{path}: corrupt image ({exc})") from None
    if a.ndim == 3 and a.shape[2] in (2, 4):
        notes.add("alpha")
        a = a[..., :-1]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if mode == "I":  # 32-bit integer (16-bit PGM): must fit 16 bits
        if a.size and (a.min() < 0 or a.max() > 65535):
            raise FormatError(f"{path}: 32-bit integer samples do not fit uint16")
        a = a.astype(np.uint16)
    elif a.dtype.kind == "u" and a.dtype.itemsize == 2:
        a = a.astype(np.uint16)  # native byte order
    elif a.dtype == np.float64:
        a = a.astype(np.float32)
    if a.dtype not in (np.uint8, np.uint16, np.float32):
        raise FormatError(f"{path}: samples of type {a.dtype} are not supported")
    return a


def read_image(path: str) -> tuple[np.ndarray, set[str]]:
    """Decode one image file.

    Returns
    -------
    array : ndarray
        (H, W) or (H, W, 3), uint8/uint16/float32, samples as stored.
    notes : set of str
        What was changed: ``"alpha"`` (dropped), ``"palette"`` (expanded to
        RGB), ``"pages"`` (later TIFF pages ignored), ``"float"`` (float16/64
        TIFF converted to float32).
    """
    notes: set[str] = set()
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError as exc:
        raise UserError(f"{path}: cannot open ({exc.strerror})") from None
    if head.startswith((b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")):
        return _read_tiff(path, notes), notes
    if head.startswith(b"\x89PNG\r\n\x1a\n") and len(head) >= 26 and head[12:16] == b"IHDR":
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        depth, ctype = head[24], head[25]
        if depth == 16 and ctype in (2, 4, 6):  # 16-bit colour / grey+alpha: Pillow would keep 8 bits
            if ctype != 2:
                notes.add("alpha")
            return _ffmpeg_decode(path, "gray16le" if ctype == 4 else "rgb48le", width, height), notes
    elif head[:2] == b"P6":
        hdr = _pnm_header(head)
        if hdr and hdr[3] > 255:
            return _ffmpeg_decode(path, "rgb48le", hdr[1], hdr[2]), notes
    return _read_pillow(path, notes), notes


# -- sidecar --------------------------------------------------------------------


def sidecar_path(pattern: str) -> str:
    """The sidecar of a sequence written to ``pattern`` (or of one file):
    the name without its number field and extension, plus ``.tvmeta.json``
    (``out/frame_%06d.png`` -> ``out/frame_.tvmeta.json``). It sorts after
    the images, so a folder still starts with an image."""
    d, base = os.path.split(pattern)
    stem = os.path.splitext(_FIELD.sub("", base.replace("%%", "%")))[0]
    return os.path.join(d, (stem or "frames") + SIDECAR_SUFFIX)


def _json(obj) -> str:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FormatError(f"metadata is not JSON-serialisable: {exc}") from None


def find_sidecar(paths: list[str]) -> tuple[str, dict, dict[str, dict]] | None:
    """The sidecar (path, document, basename -> frame record) in the first
    file's folder that lists every one of ``paths``; None if there is none."""
    folder = os.path.dirname(paths[0]) or "."
    first = os.path.basename(paths[0])
    for cand in sorted(glob.glob(os.path.join(glob.escape(folder), "*" + SIDECAR_SUFFIX))):
        try:
            with open(cand, encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, ValueError):
            continue
        if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT:
            continue
        frames = doc.get("frames")
        if not isinstance(frames, list):
            continue
        records = {r["file"]: r for r in frames if isinstance(r, dict) and isinstance(r.get("file"), str)}
        if first not in records:
            continue
        missing = [p for p in paths if os.path.basename(p) not in records]
        if missing:
            warnings.warn(f"{cand} does not list {missing[0]}: its metadata is ignored", stacklevel=3)
            return None
        return cand, doc, records
    return None


# -- reading --------------------------------------------------------------------


class Reader(FrameReader):
    """Frames from a list of image files, one file per frame.

    Parameters
    ----------
    inp : registry.Input
        ``inp.paths``: the files, in order (sidecar files among them are skipped).
    fps : float, optional
        Frame rate in frames per second: frames regular at it (even where a
        sidecar gives times).
    exposure : float, optional
        Exposure of every frame in seconds (default: the sidecar's, else the
        whole period).
    sidecar : bool
        Use the ``*.tvmeta.json`` sidecar when present (default True).
    """

    def __init__(self, inp, fps: float | None = None, exposure: float | None = None, sidecar: bool = True, **options):
        super().__init__(**options)
        if inp.stream is not None:
            inp.stream.close()  # files are opened by their decoders
        self.name = inp.name
        paths = [p for p in (inp.paths or [inp.path]) if p and not str(p).endswith(SIDECAR_SUFFIX)]
        if not paths:
            raise UserError(f"{self.name}: no image files")
        if fps is not None and not fps > 0:
            raise UserError(f"fps must be positive, got {fps!r}")
        self._paths = [str(p) for p in paths]
        self.n_frames = len(paths)
        self._fps, self._exposure = fps, exposure
        self._i = 0
        self._warned: set[str] = set()
        first, notes = read_image(self._paths[0])
        self._first = first
        found = find_sidecar(self._paths) if sidecar else None
        self._records = None
        self.header = None
        self.sidecar: str | None = None
        if found is not None:
            cand, doc, records = found
            try:
                h = StreamHeader.from_dict(doc.get("header"))
            except FormatError as exc:
                warnings.warn(f"{cand}: bad header ({exc}); ignored", stacklevel=2)
            else:
                if h.shape == first.shape and h.np_dtype == first.dtype:
                    self.header, self._records = h, records
                    self.sidecar = cand
                else:
                    warnings.warn(
                        f"{cand} describes {h.shape} {h.dtype} frames, {self._paths[0]} is {first.shape} "
                        f"{first.dtype}: sidecar ignored",
                        stacklevel=2,
                    )
        if self.header is None:
            meta = {"timing": "regular" if fps else "index", "source_format": _kind(self._paths[0])}
            if first.dtype == np.uint8:
                meta.update(transfer="srgb", transfer_assumed=True)  # 8-bit images are display-encoded
            self.header = StreamHeader.for_array(first, fps=fps, metadata=meta)
        elif fps is not None:
            self.header.fps = float(fps)
            self.header.metadata["timing"] = "regular"
        if exposure is not None or self._records is None or fps is not None:
            self.header.metadata["exposure_assumed"] = exposure is None
        self._note(notes, self._paths[0])

    def _note(self, notes: set[str], path: str) -> None:
        text = {
            "alpha": "alpha channel dropped",
            "palette": "palette expanded to RGB",
            "pages": "only the first TIFF page is read",
            "float": "float samples converted to float32",
        }
        for n in sorted(notes - self._warned):
            self._warned.add(n)
            self.header.metadata[f"{n}_note"] = text[n]
            warnings.warn(f"{path}: {text[n]}", stacklevel=3)

    def _read(self, out):
        i = self._i
        if i >= len(self._paths):
            return None
        path = self._paths[i]
        if i == 0:
            a, self._first = self._first, None
        else:
            a, notes = read_image(path)
            self._note(notes, path)
        h = self.header
        if a.shape != h.shape or a.dtype != h.np_dtype:
            raise StreamMismatchError(
                f"{path}: {_describe(a.shape, a.dtype)} image, but the sequence ({self._paths[0]}) holds "
                f"{_describe(h.shape, h.np_dtype)} frames"
            )
        if out is not None:
            h.check_frame(out)
            out[...] = a.reshape(out.shape)
            a = out
        self._i += 1
        if self._records is not None and self._fps is None:
            meta = FrameMeta.from_dict(self._records[os.path.basename(path)])
            if self._exposure is not None:
                meta.t_end = meta.t_start + self._exposure
        else:
            meta = FrameMeta.regular(i, self._fps, self._exposure)
        return a, meta


def _describe(shape, dtype) -> str:
    c = shape[2] if len(shape) == 3 else 1
    return f"{shape[1]}x{shape[0]} {'RGB' if c == 3 else 'mono'} {np.dtype(dtype)}"


def _kind(path: str) -> str:
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    return {"tif": "TIFF", "tiff": "TIFF", "jpg": "JPEG", "jpeg": "JPEG"}.get(ext, ext.upper() or "?")


# -- writing --------------------------------------------------------------------


class Writer(FrameWriter):
    """Write frames as numbered image files, plus a metadata sidecar.

    Parameters
    ----------
    dest : str
        A printf pattern (``out/frame_%05d.png``), a folder (``out/``:
        ``out/frame_%06d.png``) or one file (``still.png``: one frame only).
    header : StreamHeader
        Bayer frames are written as mono images, the layout kept in the sidecar.
    format : str, optional
        Image type (``png``, ``tiff``, ``jpeg``, ``bmp``, ``pgm``, ``ppm``);
        default: from the extension; for a folder PNG (TIFF for float32).
    quality : int
        JPEG quality, 1..100 (default 95).
    start_number : int
        Number of the first file (default 0).
    sidecar : bool
        Write the ``.tvmeta.json`` sidecar (default True).
    """

    def __init__(
        self,
        dest,
        header: StreamHeader,
        format: str | None = None,
        quality: int = 95,
        start_number: int = 0,
        sidecar: bool = True,
        **options,
    ):
        super().__init__(header)
        if options:
            raise UserError(f"image output takes no option {', '.join(sorted(options))}")
        if is_stdio(dest):
            raise UserError("image sequences cannot go to stdout; give a folder or a pattern like out/frame_%06d.png")
        d = str(dest)
        fmt = (format or "").lower().lstrip(".")
        if fmt in ("", "images"):
            fmt = None
        elif fmt not in IMAGE_TYPES:
            raise UserError(f"unknown image type {format!r} (known: {', '.join(sorted(IMAGE_TYPES))})")
        body = d.replace("%%", "")
        if "%" in body:
            if len(_FIELD.findall(body)) != 1 or "%" in _FIELD.sub("", body):
                raise UserError(f"{d}: a pattern needs exactly one number field such as %06d")
            self.pattern, self._single = d, False
        elif d.endswith(("/", os.sep)) or os.path.isdir(d):
            ext = IMAGE_TYPES[fmt] if fmt else (".tif" if header.dtype == "float32" else ".png")
            self.pattern, self._single = os.path.join(d, DEFAULT_PATTERN + ext), False
        else:
            self.pattern, self._single = d, True
        ext = os.path.splitext(self.pattern)[1].lower().lstrip(".")
        kind = IMAGE_TYPES.get(fmt or ext)
        if kind is None:
            raise UserError(f"{d}: cannot tell the image type from {ext or 'no extension'!r}; use --format png|tiff|...")
        self.kind = kind
        self._check_type(d)
        self.quality = int(quality)
        self.start_number = int(start_number)
        folder = os.path.dirname(self.pattern)
        if folder:
            try:
                os.makedirs(folder, exist_ok=True)
            except OSError as exc:
                raise UserError(f"{folder}: cannot create the folder ({exc.strerror})") from None
        self._sidecar = None
        if sidecar:
            self.sidecar = sidecar_path(self.pattern)
            self._sidecar_tmp = os.path.join(
                os.path.dirname(self.sidecar), f".{os.path.basename(self.sidecar)}.part{os.getpid()}"
            )
            head = {"format": SIDECAR_FORMAT, "version": SIDECAR_VERSION}
            head["pattern"] = os.path.basename(self.pattern)
            head["header"] = header.to_dict()
            text = _json(head)
            try:
                self._sidecar = open(self._sidecar_tmp, "w", encoding="utf-8")
            except OSError as exc:
                raise UserError(f"{self.sidecar}: cannot write ({exc.strerror})") from None
            # Streamed: the header now, one frame record per line, the end at close.
            self._sidecar.write(text[:-1] + ',"frames":[')
        self._closed = False

    def _check_type(self, d: str) -> None:
        h, k = self.header, self.kind
        what = f"{d}: {h.dtype} {h.layout} frames"
        if k == ".png" and h.dtype == "float32":
            raise UserError(f"{what}: PNG holds integers only; write TIFF (.tif) for float32")
        if k in (".jpg", ".bmp") and h.dtype != "uint8":
            name = "JPEG" if k == ".jpg" else "BMP"
            raise UserError(f"{what}: {name} holds 8 bits only; write PNG/TIFF, or convert to uint8 first")
        if k in (".pgm", ".ppm"):
            if h.dtype == "float32":
                raise UserError(f"{what}: PGM/PPM hold integers only; write TIFF for float32")
            if (k == ".pgm") != (h.channels == 1):
                raise UserError(f"{what}: PGM holds mono images, PPM RGB ones")

    def _write(self, frame) -> None:
        if self._single and self.frames_written:
            raise UserError(
                f"{self.pattern}: one image file holds one frame; give a pattern (frame_%06d.png) or a folder"
            )
        path = self.pattern if self._single else self.pattern % (self.start_number + self.frames_written)
        a = np.ascontiguousarray(frame.data)
        if a.ndim == 3 and a.shape[2] == 1:
            a = a[..., 0]
        folder, base = os.path.split(path)
        tmp = os.path.join(folder, f".{base}.part{os.getpid()}")
        try:
            self._encode(tmp, a)
            if is_special_file(path):  # /dev/null, a FIFO: its bytes copied in, never replaced by a rename
                with open(tmp, "rb") as src, open(path, "wb") as dst:
                    shutil.copyfileobj(src, dst)
            else:
                os.replace(tmp, path)
        except OSError as exc:
            raise UserError(f"{path}: cannot write ({exc.strerror or exc})") from None
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if self._sidecar is not None:
            rec = {"file": base, **frame.meta.to_dict()}
            self._sidecar.write(("\n" if not self.frames_written else ",\n") + _json(rec))

    def _encode(self, tmp: str, a: np.ndarray) -> None:
        k = self.kind
        if k == ".tif":
            import tifffile

            tifffile.imwrite(tmp, a, photometric="rgb" if a.ndim == 3 else "minisblack", metadata=None)
        elif a.dtype == np.uint16 and a.ndim == 3:  # 16-bit colour PNG/PPM: Pillow cannot, ffmpeg can
            _ffmpeg_encode(tmp, a, "png" if k == ".png" else "ppm")
        else:
            from PIL import Image

            im = Image.fromarray(a)
            if k == ".png":
                im.save(tmp, format="PNG")
            elif k == ".jpg":
                im.save(tmp, format="JPEG", quality=self.quality)
            elif k == ".bmp":
                im.save(tmp, format="BMP")
            else:
                im.save(tmp, format="PPM")  # Pillow writes PGM for mono images

    def _finish(self, complete: bool) -> None:
        if self._closed:
            return
        self._closed = True
        if self._sidecar is None:
            return
        f, self._sidecar = self._sidecar, None
        f.write(f'\n],"frame_count":{self.frames_written},"complete":{"true" if complete else "false"}}}\n')
        f.close()
        if self.frames_written:
            os.replace(self._sidecar_tmp, self.sidecar)
        else:
            os.unlink(self._sidecar_tmp)

    def close(self) -> None:
        """Finish the sidecar (the images are already complete files)."""
        self._finish(True)

    def abort(self) -> None:
        """Keep the images written so far; the sidecar says ``"complete": false``."""
        self._finish(False)


def _ffmpeg_encode(path: str, a: np.ndarray, codec: str) -> None:
    """Encode one uint16 RGB image losslessly with ffmpeg (``rgb48``)."""
    h, w = a.shape[:2]
    cmd = [_ffmpeg(), "-hide_banner", "-nostdin", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb48le"]
    cmd += ["-s", f"{w}x{h}", "-i", "pipe:0", "-frames:v", "1", "-c:v", codec, "-f", "image2", "-update", "1", "file:" + path]
    p = subprocess.run(cmd, input=a.astype("<u2", copy=False).tobytes(), capture_output=True, timeout=120)
    if p.returncode != 0:
        msg = p.stderr.decode("utf-8", "replace").strip().splitlines()
        raise FormatError(f"{path}: ffmpeg could not write the image ({msg[-1] if msg else p.returncode})")
