"""An OpenEXR reader for result uploads held in memory, for the plain form workers write:
single-part scanline, HALF/FLOAT channels without subsampling, NONE, ZIPS or ZIP compression.

OpenImageIO's Python binding reads only files, and the temporary file it needed cost a sixth of
the scheduler's CPU per tiny job (docs/results.md, "Dispatch").  This reader takes the bytes as
they are and decodes every chunk (zlib, predictor, byte interleave: the OpenEXR format), so
every pixel is checked as before.  It never decides a doubtful case: anything it does not read
exactly -- another compression or part type, an attribute it does not know the size of, an
offset table or a chunk that does not add up, a stream that does not inflate to the chunk's
size -- raises :class:`Unsupported`, and the verifier hands the bytes to OpenImageIO instead
(verify.py), which accepts or refuses with its own message.  So it accepts only what OpenEXR
reads to the same pixels (scheduler/tests/test_exr_memory.py checks that against OpenImageIO on
the fuzz corpus, worker tiles and mutations of them).
"""

from __future__ import annotations

import re
import struct
import zlib

import numpy as np

__all__ = ["Unsupported", "ExrHeader", "read_header"]

_MAGIC = b"\x76\x2f\x31\x01"
_LONG_NAMES = 0x400
_PIXEL_TYPES = {1: np.dtype("<f2"), 2: np.dtype("<f4")}  # HALF, FLOAT (UINT: OIIO normalises it)
_LINES_PER_CHUNK = {0: 1, 2: 1, 3: 16}  # NONE, ZIPS, ZIP
#: attribute types whose value has a fixed size (the rest but string and chlist: OIIO decides)
_FIXED = {
    "int": 4,
    "float": 4,
    "double": 8,
    "v2i": 8,
    "v2f": 8,
    "v3i": 12,
    "v3f": 12,
    "box2i": 16,
    "box2f": 16,
    "m33f": 36,
    "m44f": 64,
    "rational": 8,
    "chromaticities": 32,
    "compression": 1,
    "lineOrder": 1,
}
_REQUIRED = {
    "channels": "chlist",
    "compression": "compression",
    "dataWindow": "box2i",
    "displayWindow": "box2i",
    "lineOrder": "lineOrder",
    "pixelAspectRatio": "float",
    "screenWindowCenter": "v2f",
    "screenWindowWidth": "float",
}
#: attributes of tiled, deep or multi-part files: not the plain form
_OTHER_FORMS = {"tiles", "type", "name", "chunkCount", "version", "maxSamplesPerPixel"}
#: well inside OpenImageIO's limits (limits:resolution 1,048,576 per side of either window,
#: limits:channels 1,024): a larger image goes to OIIO, which refuses it
_MAX_SIDE = 1 << 16
_MAX_TEXELS = 1 << 24
# an attribute: name, type (each NUL-terminated, at most 31 bytes, 255 with the long-names flag), size
_ATTR = re.compile(rb"([^\0]{1,31})\0([^\0]{1,31})\0(.{4})", re.S)
_ATTR_LONG = re.compile(rb"([^\0]{1,255})\0([^\0]{1,255})\0(.{4})", re.S)
_MAX_CHANNELS = 64


class Unsupported(Exception):
    """Not the plain form read here (or not well-formed): OpenImageIO decides."""


def _cstr(data: bytes, pos: int, limit: int) -> tuple[bytes, int]:
    end = data.find(b"\0", pos, pos + limit + 1)
    if end < 0:
        raise Unsupported("name too long or unterminated")
    return data[pos:end], end + 1


class ExrHeader:
    """The header as verify.py's checks read an OpenImageIO spec: ``width``, ``height``,
    ``depth``, ``deep``, ``channelnames``, ``getattribute(name)`` (string attributes, any case, as
    OIIO), and
    :meth:`pixels`."""

    depth = 1
    deep = False

    def __init__(
        self,
        data: bytes,
        strings: dict[str, str],
        channels: list[tuple[str, np.dtype]],
        compression: int,
        window: tuple[int, int, int, int],
        table_at: int,
    ):
        self._data, self._strings, self._channels = data, strings, channels
        self._compression, self._table_at = compression, table_at
        self._xmin, self._ymin, xmax, ymax = window
        self.width, self.height = xmax - self._xmin + 1, ymax - self._ymin + 1
        self.channelnames = tuple(name for name, _ in channels)

    def getattribute(self, name: str):
        return self._strings.get(name.lower())

    def pixels(self) -> dict[str, np.ndarray]:
        """Every channel as float32 (height x width), every chunk decoded; Unsupported when a
        chunk or the offset table is not exactly right."""
        data, w, h = self._data, self.width, self.height
        lines = _LINES_PER_CHUNK[self._compression]
        n = -(-h // lines)
        table_end = self._table_at + 8 * n
        if table_end > len(data):
            raise Unsupported("offset table past the end")
        offsets = struct.unpack_from(f"<{n}Q", data, self._table_at)
        line_bytes = w * sum(dt.itemsize for _, dt in self._channels)
        parts = []
        for i, off in enumerate(offsets):
            if off < table_end or off + 8 > len(data):
                raise Unsupported("chunk offset out of range")
            y, size = struct.unpack_from("<ii", data, off)
            rows = min(lines, h - i * lines)
            expected = rows * line_bytes
            if y != self._ymin + i * lines or size <= 0 or off + 8 + size > len(data):
                raise Unsupported("chunk header does not match the offset table")
            packed = data[off + 8 : off + 8 + size]
            if size == expected:  # stored as is (compressing did not make it smaller)
                raw = np.frombuffer(packed, np.uint8)
            elif self._compression == 0 or size > expected:
                raise Unsupported("chunk size")
            else:
                raw = _unzip(packed, expected)
            parts.append(raw.reshape(rows, line_bytes))
        block = parts[0] if len(parts) == 1 else np.concatenate(parts)
        out, at = {}, 0
        for name, dt in self._channels:
            nbytes = w * dt.itemsize
            out[name] = np.ascontiguousarray(block[:, at : at + nbytes]).view(dt).astype(np.float32)
            at += nbytes
        return out


def _unzip(packed: bytes, expected: int) -> np.ndarray:
    """OpenEXR's ZIP(S) chunk: zlib, then the byte predictor undone, then the two halves
    interleaved back."""
    d = zlib.decompressobj()
    try:
        raw = d.decompress(packed, expected)
    except zlib.error as e:
        raise Unsupported(f"zlib: {e}") from None
    if len(raw) != expected or not d.eof or d.unused_data or d.unconsumed_tail:
        raise Unsupported("chunk does not inflate to its size")
    t = np.frombuffer(raw, np.uint8).copy()
    t[1:] ^= 0x80  # t - 128 (mod 256)
    t = np.cumsum(t, dtype=np.uint8)
    out = np.empty_like(t)
    half = (expected + 1) // 2
    out[0::2] = t[:half]
    out[1::2] = t[half:]
    return out


def read_header(data: bytes) -> ExrHeader:
    """The header of an upload in the plain form, or Unsupported."""
    if len(data) < 8 or data[:4] != _MAGIC:
        raise Unsupported("magic")
    version = int.from_bytes(data[4:8], "little")
    if version & 0xFF != 2 or version & ~(0xFF | _LONG_NAMES):
        raise Unsupported("tiled, deep, multi-part or unknown version flags")
    limit = 255 if version & _LONG_NAMES else 31
    attrs: dict[str, tuple[str, bytes]] = {}
    lowered: set[str] = set()
    pos = 8
    attr = _ATTR_LONG if version & _LONG_NAMES else _ATTR
    while True:
        m = attr.match(data, pos)
        if m is None:
            if pos < len(data) and data[pos] == 0:
                pos += 1
                break
            raise Unsupported("attribute")
        name, typ, size = m.group(1, 2, 3)
        size = int.from_bytes(size, "little", signed=True)
        pos = m.end()
        if size < 0 or pos + size > len(data):
            raise Unsupported("attribute size")
        try:
            key, kind = name.decode("ascii"), typ.decode("ascii")
        except UnicodeDecodeError:
            raise Unsupported("attribute name") from None
        low = key.lower()
        if low in lowered or key in _OTHER_FORMS:  # OIIO's getattribute ignores case
            raise Unsupported(f"attribute {key}")
        lowered.add(low)
        fixed = _FIXED.get(kind)
        if fixed is not None:
            if size != fixed:
                raise Unsupported(f"attribute {key} size")
        elif kind != "string" and kind != "chlist":
            raise Unsupported(f"attribute type {kind}")
        attrs[key] = (kind, data[pos : pos + size])
        pos += size
    for key, kind in _REQUIRED.items():
        if attrs.get(key, ("",))[0] != kind:
            raise Unsupported(f"required attribute {key}")
    strings = {}
    for key, (kind, value) in attrs.items():
        if kind == "string":
            if not value:  # OIIO reads an empty string as no attribute
                continue
            if b"\0" in value:
                raise Unsupported(f"attribute {key}")
            try:
                strings[key.lower()] = value.decode("utf-8")
            except UnicodeDecodeError:
                raise Unsupported(f"attribute {key}") from None
        elif key.lower() in ("bakefarm:job_id", "bakefarm:product"):
            raise Unsupported(f"attribute {key} is no string")  # OIIO's value and message
    compression = attrs["compression"][1][0]
    if compression not in _LINES_PER_CHUNK:
        raise Unsupported("compression")
    if attrs["lineOrder"][1][0] not in (0, 1):
        raise Unsupported("line order")
    window = struct.unpack("<4i", attrs["dataWindow"][1])
    display = struct.unpack("<4i", attrs["displayWindow"][1])
    (aspect,) = struct.unpack("<f", attrs["pixelAspectRatio"][1])
    (screen_width,) = struct.unpack("<f", attrs["screenWindowWidth"][1])
    w, h = window[2] - window[0] + 1, window[3] - window[1] + 1
    dw, dh = display[2] - display[0] + 1, display[3] - display[1] + 1
    if (
        not 0 < w <= _MAX_SIDE
        or not 0 < h <= _MAX_SIDE
        or w * h > _MAX_TEXELS
        or not 0 < dw <= _MAX_SIDE
        or not 0 < dh <= _MAX_SIDE
        or not 1e-6 <= aspect <= 1e6
        or not 0.0 <= screen_width < float("inf")
    ):
        raise Unsupported("windows")
    return ExrHeader(data, strings, _channels(attrs["channels"][1], limit), compression, window, pos)


def _channels(value: bytes, limit: int) -> list[tuple[str, np.dtype]]:
    out: list[tuple[str, np.dtype]] = []
    pos, last = 0, b""
    while True:
        if pos >= len(value):
            raise Unsupported("channel list unterminated")
        if value[pos] == 0:
            if pos + 1 != len(value) or not out:
                raise Unsupported("channel list")
            return out
        name, pos = _cstr(value, pos, limit)
        if pos + 16 > len(value) or name <= last or len(out) == _MAX_CHANNELS:  # OpenEXR keeps them sorted (a std::map)
            raise Unsupported("channel list")
        ptype, linear, reserved, xs, ys = struct.unpack_from("<iB3sii", value, pos)
        pos += 16
        if ptype not in _PIXEL_TYPES or linear > 1 or reserved != b"\0\0\0" or xs != 1 or ys != 1:
            raise Unsupported("channel type or sampling")
        try:
            out.append((name.decode("utf-8"), _PIXEL_TYPES[ptype]))
        except UnicodeDecodeError:
            raise Unsupported("channel name") from None
        last = name
