"""``edge calibrate``: learn the camera's range correction from frames of a flat target."""

from __future__ import annotations

import argparse
from pathlib import Path

from edge.calibration import O3D201_MODULATION_HZ, fit_calibration, save_calibration
from edge.frame import load_frame


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "calibrate",
        help="learn the range correction (offset, wiggling) from frames of a flat target",
        description="Each --frame is a frame of a flat, matte target that fills the view "
        "(the empty floor, a large board); the --target-distance-mm given after it, in the "
        "same order, is the true distance from the optical centre to the target plane along "
        "its normal. Frames at several distances, together spanning more than the ranges the "
        "camera sees in use, give the best correction.",
    )
    p.add_argument(
        "--frame", required=True, type=Path, action="append", help="frame file (.npz); repeat"
    )
    p.add_argument(
        "--target-distance-mm",
        required=True,
        type=float,
        action="append",
        dest="distances",
        help="distance of the target plane for the --frame in the same position; repeat",
    )
    p.add_argument("--out", required=True, type=Path, help="calibration file to write (.yaml)")
    p.add_argument("--harmonics", type=int, default=2, help="wiggling harmonics to fit (default 2)")
    p.add_argument(
        "--modulation-hz",
        type=float,
        default=O3D201_MODULATION_HZ,
        help=f"the camera's modulation frequency (default {O3D201_MODULATION_HZ:.4g}, O3D201)",
    )
    p.add_argument(
        "--margin-mm",
        type=float,
        default=100.0,
        help="how far beyond the calibrated ranges the correction is still used (default 100)",
    )
    p.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args: argparse.Namespace) -> int:
    frames = [load_frame(f) for f in args.frame]
    cal = fit_calibration(
        frames,
        args.distances,
        modulation_hz=args.modulation_hz,
        harmonics=args.harmonics,
        margin_mm=args.margin_mm,
    )
    save_calibration(cal, args.out)
    lo, hi = cal.range_mm
    print(
        f"{args.out}: range correction from {len(frames)} frame(s), ranges {lo:.0f}-{hi:.0f} mm: "
        f"offset {cal.offset_mm:+.1f} mm, rms error on the targets {cal.raw_error_mm:.1f} -> "
        f"{cal.residual_mm:.1f} mm"
    )
    return 0
