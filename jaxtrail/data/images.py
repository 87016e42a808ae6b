"""Reading real images from disk: OpenCV decode and resize, with errors that name the file.

Real images (the paired folder layout and the IDSIA frames) come in any size; they
are decoded once at build time and stored as ``uint8 [H, W, 3]`` RGB at the configured
size (the papers rescale every input to a fixed size: docs/METHOD.md, per-robot classifiers). The resize stretches:
the aspect ratio is not kept, as the papers rescale their 1920x1080 frames to
224x224.

OpenCV decodes a truncated or corrupt JPEG without complaint: it fills the missing
rows with grey (or decodes garbled blocks) and libjpeg prints a warning such as
"Corrupt JPEG data: 1199 extraneous bytes before marker 0xd9" to the process's standard
error. So before decoding we check the file's structure: a JPEG must reach its
end-of-image marker after the start of its image data, and a PNG's chunks must have
their lengths and CRCs right and end with ``IEND``. While OpenCV decodes a JPEG, the
standard error (file descriptor 2) is read back, and a libjpeg corruption warning makes
the image an error; other output is passed on. (Reading file descriptor 2 is one at a
time for the whole process, so JPEG decoding is serialized; resizing is not.) A file
that fails a check, or that OpenCV cannot decode at all, raises ``ValueError`` naming
the file (docs/DATA.md, what the build reads from a source folder).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import zlib
from pathlib import Path

import cv2
import numpy as np

from jaxtrail.checks import as_image_size

# Suffixes (lower case) that the real-data layouts accept.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")

_JPEG_SOI = b"\xff\xd8"
_JPEG_EOI = b"\xff\xd9"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Markers with no length field after them (JPEG standard, table B.1).
_JPEG_STANDALONE = frozenset([0x01, *range(0xD0, 0xD8)])


def is_image_file(path: str | os.PathLike) -> bool:
    """True if ``path`` has one of :data:`IMAGE_SUFFIXES` (case-insensitive)."""
    return Path(path).suffix.lower() in IMAGE_SUFFIXES


def _jpeg_problem(data: bytes) -> str | None:
    """Returns why ``data`` is not a complete JPEG, or None if it looks complete.

    Walks the top-level segments (so a thumbnail inside an APP1 segment, which has
    its own markers, is skipped) to the first start-of-scan, then requires an
    end-of-image marker after it. In entropy-coded data 0xFF is always followed by
    0x00 or a restart marker, so 0xFFD9 there can only be the real end of image.
    """
    if not data.startswith(_JPEG_SOI):
        return "not a JPEG (no start-of-image marker)"
    pos = 2
    n = len(data)
    while True:
        # Fill bytes (0xFF 0xFF ...) may precede a marker.
        while pos < n and data[pos] == 0xFF and pos + 1 < n and data[pos + 1] == 0xFF:
            pos += 1
        if pos + 2 > n:
            return "truncated JPEG (ends inside its header segments)"
        if data[pos] != 0xFF:
            return f"corrupt JPEG (expected a marker at byte {pos})"
        marker = data[pos + 1]
        if marker == 0xD9:
            return "corrupt JPEG (end-of-image before any image data)"
        if marker in _JPEG_STANDALONE:
            pos += 2
            continue
        if pos + 4 > n:
            return "truncated JPEG (ends inside a segment header)"
        length = int.from_bytes(data[pos + 2:pos + 4], "big")
        if length < 2:
            return f"corrupt JPEG (segment length {length} at byte {pos})"
        segment_end = pos + 2 + length
        if segment_end > n:
            return "truncated JPEG (ends inside a header segment)"
        if marker == 0xDA:  # start of scan: entropy-coded data follows
            if data.find(_JPEG_EOI, segment_end) < 0:
                return "truncated JPEG (no end-of-image marker after the image data)"
            return None
        pos = segment_end


def _png_problem(data: bytes) -> str | None:
    """Returns why ``data`` is not a complete, intact PNG, or None.

    Walks the chunks (length, type, data, CRC-32 of type and data) from the signature
    to ``IEND``, which must end the file.
    """
    if not data.startswith(_PNG_SIGNATURE):
        return "not a PNG (bad signature)"
    pos = len(_PNG_SIGNATURE)
    n = len(data)
    while True:
        if pos + 12 > n:
            return "truncated PNG (no IEND chunk at the end)"
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        end = pos + 12 + length
        if end > n:
            return f"truncated PNG (chunk {kind!r} at byte {pos} runs past the end; no IEND chunk)"
        crc = int.from_bytes(data[end - 4:end], "big")
        if zlib.crc32(data[pos + 4:end - 4]) != crc:
            return f"corrupt PNG (CRC mismatch in chunk {kind!r} at byte {pos})"
        if kind == b"IEND":
            return None if end == n else f"corrupt PNG ({n - end} bytes after the IEND chunk)"
        pos = end


def check_image_bytes(data: bytes, suffix: str) -> str | None:
    """Structural check of an encoded image; returns the problem or None.

    Args:
      data: the file's bytes.
      suffix: the file suffix, e.g. ``".jpg"`` (the format is also sniffed from the
        bytes, so a PNG named ``.jpg`` is checked as a PNG).
    """
    if not data:
        return "empty file"
    if data.startswith(_JPEG_SOI):
        return _jpeg_problem(data)
    if data.startswith(_PNG_SIGNATURE):
        return _png_problem(data)
    return f"not a JPEG or PNG image (suffix {suffix!r}, unknown content)"


# libjpeg's warnings that mean the image data is damaged (libjpeg-turbo's jerror.h).
_JPEG_CORRUPTION = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid SOS parameters",
                    "Inconsistent progression sequence", "Huffman", "Bogus")
_STDERR_LOCK = threading.Lock()
_capture_file = None


def _imdecode_reading_stderr(buffer: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` with what the decoder wrote to file descriptor 2 meanwhile."""
    global _capture_file
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, OSError, ValueError):
            pass
        try:
            saved = os.dup(2)
        except OSError:  # no standard error to read back
            return cv2.imdecode(buffer, cv2.IMREAD_COLOR), ""
        try:
            if _capture_file is None:
                _capture_file = tempfile.TemporaryFile()
            fd = _capture_file.fileno()
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.dup2(fd, 2)
            try:
                image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
            finally:
                os.dup2(saved, 2)
            size = os.lseek(fd, 0, os.SEEK_CUR)
            os.lseek(fd, 0, os.SEEK_SET)
            written = os.read(fd, size) if size else b""
        finally:
            os.close(saved)
    return image, written.decode("utf-8", "replace")


def decode_image(data: bytes, where: str) -> np.ndarray:
    """Decodes JPEG/PNG bytes to RGB ``uint8 [h, w, 3]`` at the file's own size.

    Args:
      data: encoded bytes.
      where: the file name, used in error messages.

    Raises:
      ValueError: naming ``where`` if the bytes are truncated or undecodable.
    """
    problem = check_image_bytes(data, Path(where).suffix)
    if problem is not None:
        raise ValueError(f"{where}: {problem}")
    buffer = np.frombuffer(data, dtype=np.uint8)
    if data.startswith(_JPEG_SOI):
        bgr, messages = _imdecode_reading_stderr(buffer)
        corrupt = [line.strip() for line in messages.splitlines()
                   if any(word in line for word in _JPEG_CORRUPTION)]
        if corrupt:
            raise ValueError(f"{where}: corrupt JPEG data (the decoder says: {corrupt[0]}); "
                             "OpenCV would fill the damaged part with grey or garbled blocks")
        if messages:
            os.write(2, messages.encode())  # not ours to keep
    else:
        bgr = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.size == 0:
        raise ValueError(f"{where}: OpenCV could not decode the image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def resize_image(image: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Resizes ``uint8 [h, w, 3]`` to ``uint8 [H, W, 3]`` with ``image_size = (H, W)``.

    Area averaging when shrinking (no aliasing), bilinear when enlarging.
    """
    height, width = int(image_size[0]), int(image_size[1])
    if image.shape[:2] == (height, width):
        return np.ascontiguousarray(image)
    shrinking = image.shape[0] * image.shape[1] > height * width
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interpolation)


def check_image_size(image_size, where: str = "image_size") -> tuple[int, int]:
    """``(H, W)`` of an int (a square) or a pair of positive ints; raises ``ValueError`` naming ``where``."""
    return as_image_size(image_size, where)


def read_image(path: str | os.PathLike, image_size: tuple[int, int]) -> np.ndarray:
    """Reads one image file, checked, decoded and resized.

    Args:
      path: a ``.jpg`` / ``.jpeg`` / ``.png`` file.
      image_size: ``(H, W)`` of the result.

    Returns:
      ``UInt8[ndarray, "H W 3"]`` RGB.

    Raises:
      ValueError: naming the file if it cannot be read, is truncated or undecodable.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"{path}: cannot read the file ({err.strerror or err})") from err
    return resize_image(decode_image(data, str(path)), image_size)
