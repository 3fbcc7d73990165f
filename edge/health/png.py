"""A minimal PNG writer (stdlib ``zlib`` and ``struct``): 8-bit RGB, no filtering.

Enough for the cycle picture; it keeps an image library out of the appliance.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
from numpy.typing import NDArray

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def encode_png(rgb: NDArray[np.uint8], level: int = 6) -> bytes:
    """Encode an (rows, cols, 3) uint8 image as PNG bytes.

    Each scanline is stored with filter type 0 (none); ``level`` is zlib's.
    """
    image = np.asarray(rgb)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"encode_png needs (rows, cols, 3) uint8, got {image.dtype} {image.shape}")
    rows, cols = image.shape[:2]
    if rows == 0 or cols == 0:
        raise ValueError("encode_png needs a non-empty image")
    # Colour type 2 (truecolour), bit depth 8, deflate, adaptive filtering set, no interlace.
    header = struct.pack(">IIBBBBB", cols, rows, 8, 2, 0, 0, 0)
    scanlines = np.concatenate(
        [np.zeros((rows, 1), dtype=np.uint8), np.ascontiguousarray(image).reshape(rows, -1)],
        axis=1,
    )
    return (
        PNG_SIGNATURE
        + _chunk(b"IHDR", header)
        + _chunk(b"IDAT", zlib.compress(scanlines.tobytes(), level))
        + _chunk(b"IEND", b"")
    )
