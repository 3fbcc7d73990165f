"""Recorded frames as a camera: a folder of ``.npz`` frame files, served in name order.

:class:`FrameFolder` is the frame source (the emulator serves from it too);
:class:`ReplayCamera` puts it behind the same interface as the O3D201 driver,
for offline runs and the demo.
"""

from __future__ import annotations

import logging
from pathlib import Path

from edge.camera.base import CameraContext, CameraInfo
from edge.errors import CameraError, CameraInitError
from edge.frame import Frame, load_frame

logger = logging.getLogger(__name__)


class FrameFolder:
    """The frame files of a folder (``*.npz``, sorted by name), read on demand.

    Calling it with a frame number returns that frame, counting round the
    folder: ``folder(n)`` is file ``n % len(folder)``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise CameraInitError(f"{self.path}: not a folder of frame files")
        self.files = tuple(sorted(self.path.glob("*.npz")))
        if not self.files:
            raise CameraInitError(f"{self.path}: no frame files (*.npz) in it")

    def __len__(self) -> int:
        return len(self.files)

    def __call__(self, number: int) -> Frame:
        return load_frame(self.files[number % len(self.files)])


class ReplayCamera(CameraContext):
    """Serves a folder of recorded frames through the camera interface.

    Parameters
    ----------
    path
        Folder of ``.npz`` frame files, served in name order.
    loop
        Start again after the last file; without it, a grab past the end
        raises :class:`~edge.errors.CameraError`.
    """

    def __init__(self, path: str | Path, loop: bool = True) -> None:
        self.path = Path(path)
        self.loop = loop
        self._folder: FrameFolder | None = None
        self._next = 0

    @property
    def connected(self) -> bool:
        return self._folder is not None

    def open(self) -> CameraInfo:
        """List the folder; raises :class:`~edge.errors.CameraInitError` when it has no frames."""
        if self._folder is None:
            self._folder = FrameFolder(self.path)
            logger.info("replay camera: %d frames in %s", len(self._folder), self.path)
        return CameraInfo("replay", "", str(self.path), notes=(f"{len(self._folder)} frame files",))

    def grab(self) -> Frame:
        """The next recorded frame (a bad file raises :class:`~edge.errors.FrameError`)."""
        if self._folder is None:
            raise CameraError(f"replay camera {self.path}: grab() before open() or after close()")
        if self._next >= len(self._folder) and not self.loop:
            raise CameraError(
                f"replay camera {self.path}: all {len(self._folder)} frames served (loop is off)"
            )
        frame = self._folder(self._next)
        self._next += 1
        return frame

    def close(self) -> None:
        self._folder = None
        self._next = 0
