"""Reading real images from disk: OpenCV decode and resize, with errors that name the file.

Real images (the paired folder layout and the IDSIA frames) come in any size; they
are decoded once at build time and stored as ``uint8 [H, W, 3]`` RGB at the configured
size (the papers rescale every input to a fixed size: docs/METHOD.md, per-robot classifiers). The resize stretches:
the aspect ratio is not kept, as the papers rescale their 1920x1080 frames to
224x224.

OpenCV decodes a truncated JPEG without complaint (it fills the missing rows with
grey and prints a warning), so before decoding we check the file's structure: a
JPEG must reach its end-of-image marker after the start of its image data, and a
PNG must end with its ``IEND`` chunk. A file that fails either check, or that
OpenCV cannot decode at all, raises ``ValueError`` naming the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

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
    """Returns why ``data`` is not a complete PNG, or None if it ends with IEND."""
    if not data.startswith(_PNG_SIGNATURE):
        return "not a PNG (bad signature)"
    # The IEND chunk is length 0, type "IEND", CRC: the file's last 12 bytes.
    if len(data) < len(_PNG_SIGNATURE) + 12 or data[-8:-4] != b"IEND":
        return "truncated PNG (no IEND chunk at the end)"
    return None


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
    """Validates an ``(H, W)`` pair of positive ints; raises ``ValueError`` naming ``where``."""
    try:
        height, width = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be two integers (H, W), got {image_size!r}") from None
    if height <= 0 or width <= 0 or (height, width) != tuple(image_size):
        raise ValueError(f"{where} must be two positive integers (H, W), got {image_size!r}")
    return height, width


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
