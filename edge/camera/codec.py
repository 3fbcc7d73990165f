"""Sans-I/O codec of the O3D201 image channel: blocks of big-endian float32.

The camera answers each requested letter with one *block*: a header of
``HeaderSize`` bytes followed by ``DataSize`` bytes of pixels, 50 rows of 64,
row-major (``index = row * 64 + col``). Every word is an IEEE-754 float32 in
big-endian byte order (:data:`WIRE_FLOAT`), header words included. The header
length is read from word 1 rather than assumed: 94 floats (376 bytes) on the
common firmware, 103 floats (412 bytes) on another.

Everything here is a pure function over ``bytes`` and arrays; sockets live in
:mod:`edge.camera.channel` and the emulator. Decoding errors raise
:class:`~edge.errors.CameraFrameError` naming the block, the header field and
the value found.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.errors import CameraFrameError, FrameError
from edge.frame import Frame, make_frame

WIRE_FLOAT = np.dtype(">f4")  # the camera's only word type: big-endian IEEE-754 float32
WORD = WIRE_FLOAT.itemsize
ROWS, COLS = 50, 64
PIXEL_BYTES = ROWS * COLS * WORD  # DataSize of every O3D201 image: 12,800
PREFIX_BYTES = 2 * WORD  # DataSize and HeaderSize: enough to know a block's length
HEADER_FLOATS = (94, 103)  # the header lengths public sources have seen
MIN_HEADER_BYTES = 30 * WORD  # up to the last documented word (29, inter-frame mute)
MAX_HEADER_BYTES = 256 * WORD  # beyond this a HeaderSize is garbage, not a new firmware
AXES = ("x", "y", "z")


class ImageType(IntEnum):
    """The ``ImageType`` header word of each image the camera delivers."""

    DISTANCE = 1
    AMPLITUDE = 3
    NORMAL_X = 5
    NORMAL_Y = 6
    NORMAL_Z = 7
    X = 8
    Y = 9
    Z = 10


# The letter a client sends for each image (upper case asks for a fresh frame).
LETTERS: dict[str, ImageType] = {
    "d": ImageType.DISTANCE,
    "i": ImageType.AMPLITUDE,
    "e": ImageType.NORMAL_X,
    "f": ImageType.NORMAL_Y,
    "g": ImageType.NORMAL_Z,
    "x": ImageType.X,
    "y": ImageType.Y,
    "z": ImageType.Z,
}
QUIT = b"q"  # closes the image connection

# Header words by name (index = float position in the header).
HEADER_WORDS: dict[str, int] = {
    "data_size": 0,
    "header_size": 1,
    "image_type": 2,
    "version": 3,  # frame counter
    "sampling_mode": 4,
    "illu_mode": 5,
    "frequency_mode": 6,
    "unambiguous_range": 7,
    "evaluation_time_ms": 8,
    "integration_time_0": 9,
    "integration_time_1": 10,
    "timestamp_s": 11,
    "timestamp_us": 12,
    "median_filter": 13,
    "mean_filter": 14,
    "valid_image": 19,
    "error_code": 20,
    "trigger_mode": 24,
    "inter_frame_mute": 29,
}

Image = NDArray[np.float32]


@dataclass(frozen=True)
class BlockHeader:
    """The header of one block, kept as sent (every bit); documented words by name."""

    raw: bytes  # big-endian float32 words, as on the wire

    @classmethod
    def from_words(cls, words: Any) -> BlockHeader:
        return cls(np.asarray(words, dtype=WIRE_FLOAT).tobytes())

    @functools.cached_property
    def words(self) -> tuple[float, ...]:
        return tuple(float(w) for w in np.frombuffer(self.raw, dtype=WIRE_FLOAT))

    def __getitem__(self, name: str) -> float:
        return self.words[HEADER_WORDS[name]]

    @property
    def header_size(self) -> int:
        return int(self["header_size"])

    @property
    def data_size(self) -> int:
        return int(self["data_size"])

    @property
    def image_type(self) -> float:
        return self["image_type"]

    @property
    def version(self) -> float:
        return self["version"]

    def fields(self) -> dict[str, float]:
        """The documented words by name (for logs and ``edge camera-info``)."""
        return {name: self.words[i] for name, i in HEADER_WORDS.items() if i < len(self.words)}


@dataclass(frozen=True)
class Block:
    """One decoded block: header and a (50, 64) float32 image in native byte order."""

    header: BlockHeader
    pixels: Image


def make_header(kind: ImageType, header_floats: int = 94, **fields: float) -> BlockHeader:
    """A consistent header for an image of type ``kind``; ``fields`` set words by name.

    ``data_size``, ``header_size`` and ``image_type`` default to the truth;
    passing them makes a header that lies (the emulator's fault injection does).
    """
    if header_floats * WORD < MIN_HEADER_BYTES:
        raise ValueError(f"header_floats must be at least {MIN_HEADER_BYTES // WORD}")
    unknown = sorted(set(fields) - set(HEADER_WORDS))
    if unknown:
        raise ValueError(f"unknown header field(s) {unknown}; known: {sorted(HEADER_WORDS)}")
    words = [0.0] * header_floats
    values = {
        "data_size": PIXEL_BYTES,
        "header_size": header_floats * WORD,
        "image_type": int(kind),
        "valid_image": 1,
        **fields,
    }
    for name, value in values.items():
        words[HEADER_WORDS[name]] = float(value)
    return BlockHeader.from_words(words)


def encode_block(header: BlockHeader, pixels: Any) -> bytes:
    """Header words then pixels, row-major, as big-endian float32 (the wire format)."""
    image = np.asarray(pixels, dtype=np.float32)
    if image.shape != (ROWS, COLS):
        raise ValueError(f"pixels must have shape {(ROWS, COLS)}, got {image.shape}")
    return header.raw + image.astype(WIRE_FLOAT).tobytes()


def block_lengths(prefix: bytes, what: str = "block") -> tuple[int, int]:
    """``(HeaderSize, DataSize)`` in bytes from a block's first 8 bytes, checked.

    These two words decide how many bytes to read next, so a value that is not
    a plausible O3D201 size is refused here, before anything else is read.
    """
    if len(prefix) != PREFIX_BYTES:
        raise ValueError(f"need the first {PREFIX_BYTES} bytes of a block, got {len(prefix)}")
    data_size, header_size = (float(v) for v in np.frombuffer(prefix, dtype=WIRE_FLOAT))
    if data_size != PIXEL_BYTES:
        raise CameraFrameError(
            f"{what}: header field DataSize = {data_size:g}, expected {PIXEL_BYTES} "
            f"({ROWS}x{COLS} float32 pixels)"
        )
    if not (
        math.isfinite(header_size)
        and header_size.is_integer()
        and MIN_HEADER_BYTES <= header_size <= MAX_HEADER_BYTES
        and header_size % WORD == 0
    ):
        raise CameraFrameError(
            f"{what}: header field HeaderSize = {header_size:g} bytes is not a header length "
            f"(a multiple of {WORD} in [{MIN_HEADER_BYTES}, {MAX_HEADER_BYTES}]; "
            f"known: {[n * WORD for n in HEADER_FLOATS]})"
        )
    return int(header_size), int(data_size)


def decode_block(data: bytes, what: str = "block") -> Block:
    """Decode one whole block (header and pixels); its length must match its header."""
    if len(data) < PREFIX_BYTES:
        raise CameraFrameError(
            f"{what}: {len(data)} bytes, not even a block's first {PREFIX_BYTES}"
        )
    header_size, data_size = block_lengths(data[:PREFIX_BYTES], what)
    if len(data) != header_size + data_size:
        raise CameraFrameError(
            f"{what}: {len(data)} bytes, but its header announces "
            f"{header_size} + {data_size} = {header_size + data_size}"
        )
    pixels = np.frombuffer(data, dtype=WIRE_FLOAT, offset=header_size).astype(np.float32)
    return Block(BlockHeader(data[:header_size]), pixels.reshape(ROWS, COLS))


def check_block(block: Block, expected: ImageType, what: str = "block") -> None:
    """Refuse a block of the wrong image type or one the camera marks as invalid."""
    header = block.header
    if header.image_type != int(expected):
        raise CameraFrameError(
            f"{what}: header field ImageType = {header.image_type:g}, expected "
            f"{int(expected)} ({expected.name.lower()})"
        )
    if header["valid_image"] != 1.0:
        raise CameraFrameError(
            f"{what}: the camera marks the image invalid (ValidImage = "
            f"{header['valid_image']:g}, ErrorCode = {header['error_code']:g})"
        )
    if header["error_code"] != 0.0:
        raise CameraFrameError(f"{what}: header field ErrorCode = {header['error_code']:g}")


def check_same_frame(blocks: Mapping[ImageType, Block], what: str = "frame") -> None:
    """Refuse blocks whose frame counters (header word ``Version``) differ."""
    counters = {kind.name.lower(): block.header.version for kind, block in blocks.items()}
    if len(set(counters.values())) > 1:
        raise CameraFrameError(
            f"{what}: blocks come from different frames (frame counters {counters})"
        )


def request(letters: str, fresh: bool = True) -> bytes:
    """The bytes asking for one block per letter; ``fresh`` upper-cases the first letter."""
    unknown = sorted(set(letters) - set(LETTERS))
    if not letters or unknown:
        raise ValueError(f"image letters must be some of {''.join(LETTERS)!r}, got {letters!r}")
    text = letters[0].upper() + letters[1:] if fresh else letters
    return text.encode("ascii")


# --------------------------------------------------------------------------- axes


def parse_axis_map(
    axis_map: tuple[str, str, str],
) -> tuple[tuple[int, int, int], tuple[float, float, float]]:
    """Indices and signs of the camera images that give the frame's x, y and z.

    ``("x", "y", "z")`` takes the camera's images as they are; ``("-y", "x",
    "z")`` takes the frame's x from the camera's y image negated, and so on.
    """
    if len(axis_map) != 3:
        raise ValueError(f"axis_map needs 3 entries, got {list(axis_map)}")
    indices: list[int] = []
    signs: list[float] = []
    for entry in axis_map:
        name = entry.strip().lstrip("+-")
        if name not in AXES:
            raise ValueError(f"axis_map entry {entry!r} must be one of x, y, z, -x, -y, -z")
        indices.append(AXES.index(name))
        signs.append(-1.0 if entry.strip().startswith("-") else 1.0)
    if len(set(indices)) != 3:
        raise ValueError(f"axis_map {list(axis_map)} must use each of x, y and z once")
    return (indices[0], indices[1], indices[2]), (signs[0], signs[1], signs[2])


# --------------------------------------------------------------------------- frames


def frame_letters(xyz_source: str) -> str:
    """The images a frame is assembled from: distance, amplitude and x/y/z or the normals."""
    if xyz_source == "xyz":
        return "dixyz"
    if xyz_source == "normals":
        return "diefg"
    raise ValueError(f"xyz_source must be 'xyz' or 'normals', got {xyz_source!r}")


def assemble_frame(
    images: Mapping[ImageType, Image],
    axis_map: tuple[str, str, str] = ("x", "y", "z"),
    source: str = "<o3d201>",
) -> Frame:
    """Build a frame in the spec's camera frame from the camera's images.

    Parameters
    ----------
    images
        (50, 64) float32 images by type: ``DISTANCE`` and ``AMPLITUDE``, and
        either ``X``, ``Y``, ``Z`` or the unit normals ``NORMAL_X/Y/Z`` (then
        x/y/z = distance * normal). Metres.
    axis_map
        Which camera image (and sign) gives the frame's x, y, z; see
        :func:`parse_axis_map`.
    source
        Name of the frame in messages.

    Returns
    -------
    Frame
        ``x, y, z`` in metres; pixels whose distance is not positive are
        invalid and keep the camera's code in ``z`` (-1 over-exposed, -2
        under-exposed), their ``x, y`` as the camera sent them.
    """
    indices, signs = parse_axis_map(axis_map)
    distance = _image(images, ImageType.DISTANCE, source)
    amplitude = _image(images, ImageType.AMPLITUDE, source)
    if all(t in images for t in (ImageType.X, ImageType.Y, ImageType.Z)):
        raw = [_image(images, t, source) for t in (ImageType.X, ImageType.Y, ImageType.Z)]
    elif all(t in images for t in (ImageType.NORMAL_X, ImageType.NORMAL_Y, ImageType.NORMAL_Z)):
        valid = distance > 0
        raw = [
            np.where(valid, distance * _image(images, t, source), np.float32(0.0))
            for t in (ImageType.NORMAL_X, ImageType.NORMAL_Y, ImageType.NORMAL_Z)
        ]
    else:
        raise CameraFrameError(f"{source}: need the x, y, z images or the three normals")
    x, y, z = (raw[i] if s > 0 else -raw[i] for i, s in zip(indices, signs, strict=True))
    valid = distance > 0
    inconsistent = int((valid & ~(z > 0)).sum())
    if inconsistent > valid.sum() / 2:
        raise CameraFrameError(
            f"{source}: {inconsistent} of {int(valid.sum())} pixels with a valid distance have "
            f"z <= 0 in the camera frame: check the camera's axis_map (now {list(axis_map)})"
        )
    z = np.where(valid, z, distance).astype(np.float32)
    try:
        return make_frame(x, y, z, amplitude, source=source)
    except FrameError as err:
        raise CameraFrameError(str(err)) from err


def frame_images(
    frame: Frame, axis_map: tuple[str, str, str] = ("x", "y", "z")
) -> dict[ImageType, Image]:
    """The images a camera would send for ``frame``: the inverse of :func:`assemble_frame`.

    Invalid pixels get their ``z`` code as distance and zero normals; the
    amplitude is zero when the frame has none.
    """
    if frame.shape != (ROWS, COLS):
        raise ValueError(f"an O3D201 frame is {ROWS}x{COLS}, got {frame.shape[0]}x{frame.shape[1]}")
    indices, signs = parse_axis_map(axis_map)
    raw: list[Image] = [frame.x, frame.y, frame.z]  # placeholders, each replaced below
    for image, i, s in zip((frame.x, frame.y, frame.z), indices, signs, strict=True):
        raw[i] = image.copy() if s > 0 else -image
    valid = frame.valid
    points = np.stack(raw, axis=-1).astype(np.float64)
    norm = np.linalg.norm(points, axis=-1)
    distance = np.where(valid, norm, frame.z).astype(np.float32)
    safe = np.where(valid & (norm > 0), norm, 1.0)
    normals = np.where(valid[..., None], points / safe[..., None], 0.0).astype(np.float32)
    amplitude = (
        frame.amplitude if frame.amplitude is not None else np.zeros((ROWS, COLS), np.float32)
    )
    return {
        ImageType.DISTANCE: distance,
        ImageType.AMPLITUDE: amplitude.astype(np.float32),
        ImageType.NORMAL_X: normals[..., 0],
        ImageType.NORMAL_Y: normals[..., 1],
        ImageType.NORMAL_Z: normals[..., 2],
        ImageType.X: raw[0],
        ImageType.Y: raw[1],
        ImageType.Z: raw[2],
    }


def _image(images: Mapping[ImageType, Image], kind: ImageType, source: str) -> Image:
    if kind not in images:
        raise CameraFrameError(f"{source}: the {kind.name.lower()} image is missing")
    image = np.asarray(images[kind], dtype=np.float32)
    if image.shape != (ROWS, COLS):
        raise CameraFrameError(f"{source}: {kind.name.lower()} image has shape {image.shape}")
    return image
