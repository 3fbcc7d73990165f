"""Flat calibration targets: the empty floor seen from a chosen distance.

``edge calibrate`` learns the range correction from frames of a flat, matte
target at known distances; these are the simulator's. The distance from the
optical centre to the floor along its normal is the camera height.
"""

from __future__ import annotations

import numpy as np

from edge.frame import Frame
from edge.geometry import FloatArray
from edge.sim.render import RESOLUTIONS, CameraPose, PMDModel, Scene, Surface, render

FLOOR = Surface(0.3)  # the simulator's grey floor


def flat_target(
    distance_mm: float,
    seed: int,
    *,
    tilt_deg: float = 1.0,
    resolution: str = "64x50",
    pmd: PMDModel | None = None,
    reflectivity: float = FLOOR.reflectivity,
) -> tuple[Frame, FloatArray]:
    """A frame of the empty floor ``distance_mm`` away, camera tilted by ``tilt_deg``.

    Returns the frame and the floor's unit normal in the camera frame, pointing
    away from the camera (true range of ray ``u``: ``distance_mm / (u . n)``).
    """
    rng = np.random.default_rng(seed)
    split = rng.uniform(0, 2 * np.pi)
    pose = CameraPose(
        height_mm=distance_mm,
        tilt_x_deg=tilt_deg * np.cos(split),
        tilt_y_deg=tilt_deg * np.sin(split),
    )
    frame = render(
        Scene(floor=Surface(reflectivity)),
        RESOLUTIONS[resolution],
        pose,
        pmd if pmd is not None else PMDModel(),
        rng,
    )
    # The world's -z (down, away from the camera) in camera coordinates.
    normal = pose.rotation.T @ np.array([0.0, 0.0, -1.0])
    return frame, normal
