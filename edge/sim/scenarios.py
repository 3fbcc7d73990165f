"""Synthetic pallet scenes with ground truth: loads, perturbations, faults.

A scenario builds the nominal model (what the palletizer recorded), the real
scene (what is on the pallet: parcels a few mm off size and place, bulged
tops, tape, the perturbation under test) and the truth in the spec's ground
frame. Everything is drawn from one ``numpy`` generator, so a seed
reproduces a scene exactly.

Seeds below 1000 are for tests and tuning; benchmarks use seeds from
``BENCH_SEED_BASE`` on, which tuning never sees.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np

from edge.frame import Frame
from edge.geometry import rect_penetration, rotation_2d, wrap_half_turn_deg
from edge.model import PalletModel, PalletSpec, Parcel
from edge.sim.render import (
    RESOLUTIONS,
    Box,
    CameraPose,
    CameraSpec,
    Cylinder,
    PMDModel,
    Scene,
    Surface,
    TopMarks,
    render,
)

BENCH_SEED_BASE = 100_000

SCENARIOS: tuple[str, ...] = (
    "clean",
    "shift",
    "rotate",
    "missing",
    "extra",
    "foreign_load",
    "foreign_deck",
    "missing_layer",
    "partial",
)
PATTERNS: tuple[str, ...] = ("columns", "rows", "brown", "mixed")

WHITE_SIZE = (400.0, 300.0, 260.0)  # the paper's white parcels
BROWN_SIZE = (380.0, 280.0, 280.0)  # the paper's brown parcels
WHITE = Surface(0.8)
BROWN = Surface(0.35)
WOOD = Surface(0.5)


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines one synthetic scene."""

    scenario: str = "clean"
    layers: int = 3
    pattern: str = "columns"  # the top layer's; "interlocked" alternates columns/rows below
    interlocked: bool = False
    resolution: str = "64x50"
    tilt_deg: float = 0.0  # camera tilt, split randomly between its x and y axes
    offset_mm: float = 50.0  # largest pallet placement offset in x and y
    offset_deg: float = 3.0  # largest pallet placement turn
    tape: str = "normal"
    shift_mm: float = 100.0  # for "shift"
    shift_axis: str = "x"  # "x" or "y" (ground axes)
    rotate_deg: float = 15.0  # for "rotate"
    size_error_mm: float = 3.0  # sigma of the real sizes against nominal
    jitter_mm: float = 3.0  # sigma of the real positions against nominal
    jitter_deg: float = 0.5
    bulge_mm: float = 6.0  # largest bulge of a top face
    swap_orientation: bool = True  # write some parcels as [b, a] at yaw+90 in the model
    picked: int = 2  # parcels taken from the top layer for "partial"
    pmd: PMDModel = field(default_factory=PMDModel)
    camera_height_mm: float = 3100.0

    @property
    def camera(self) -> CameraSpec:
        return RESOLUTIONS[self.resolution]


@dataclass(frozen=True)
class Truth:
    """Ground truth of a scene, in the ground frame (mm, degrees)."""

    spec: SceneSpec
    seed: int
    expected_verdict: str
    expected_reasons: tuple[str, ...]
    parcels: dict[str, dict[str, Any]]  # id → {present, x_mm, y_mm, z_mm, yaw_deg}
    target: str | None  # the parcel the perturbation acted on
    pallet: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        spec = {k: v for k, v in self.spec.__dict__.items() if k != "pmd"}
        return {
            "scene": spec,
            "seed": self.seed,
            "expected_verdict": self.expected_verdict,
            "expected_reasons": list(self.expected_reasons),
            "target": self.target,
            "pallet": self.pallet,
            "parcels": self.parcels,
        }


@dataclass(frozen=True)
class SimulatedScene:
    frame: Frame
    model: PalletModel
    truth: Truth
    # What :func:`rerender` needs to take the same scene again (e.g. after a pick).
    world: Scene = field(default_factory=Scene)  # ground frame
    pose: CameraPose | None = None
    parcel_boxes: dict[str, Box] = field(default_factory=dict)  # id → its box in ``world``


# --------------------------------------------------------------------------- layers


def layer_footprints(
    pattern: str,
) -> list[tuple[tuple[float, float], tuple[float, float, float], float]]:
    """Parcels of one layer in the pallet frame: (centre, size, yaw_deg)."""
    if pattern == "columns":  # 8 white parcels, long side along y, no gaps
        return [
            ((150.0 + 300 * i, 200.0 + 400 * j), WHITE_SIZE, 90.0)
            for j in range(2)
            for i in range(4)
        ]
    if pattern == "rows":  # 6 white parcels, long side along x, centred in y
        return [
            ((200.0 + 400 * i, 250.0 + 300 * j), WHITE_SIZE, 0.0)
            for j in range(2)
            for i in range(3)
        ]
    if pattern == "brown":  # 8 brown parcels with 20 mm gaps
        return [
            ((10 + 140.0 + 300 * i, 10 + 190.0 + 400 * j), BROWN_SIZE, 90.0)
            for j in range(2)
            for i in range(4)
        ]
    if pattern == "mixed":  # two 600x400 parcels and four white ones
        big = (600.0, 400.0, 260.0)
        return [((300.0, 200.0), big, 0.0), ((300.0, 600.0), big, 0.0)] + [
            ((750.0 + 300 * i, 200.0 + 400 * j), WHITE_SIZE, 90.0)
            for j in range(2)
            for i in range(2)
        ]
    raise ValueError(f"unknown pattern {pattern!r}; choose from {PATTERNS}")


def nominal_model(spec: SceneSpec, rng: np.random.Generator, pallet_id: str) -> PalletModel:
    """The palletizer's record of the load."""
    parcels: list[Parcel] = []
    base = 0.0
    for layer in range(spec.layers):
        pattern = spec.pattern
        # Interlocked loads alternate patterns; ``pattern`` is the top layer's.
        if spec.interlocked and (spec.layers - 1 - layer) % 2 == 1:
            pattern = "rows" if spec.pattern == "columns" else "columns"
        height = 0.0
        for n, (center, size, yaw) in enumerate(layer_footprints(pattern)):
            sx, sy, sz = size
            if spec.swap_orientation and rng.random() < 0.5:
                sx, sy, yaw = sy, sx, yaw - 90.0
            parcels.append(
                Parcel(
                    f"L{layer + 1}-{n + 1:02d}",
                    (sx, sy, sz),
                    center,
                    float(wrap_half_turn_deg(yaw)),
                    base,
                )
            )
            height = max(height, sz)
        base += height
    return PalletModel(pallet_id, tuple(parcels), PalletSpec())


# --------------------------------------------------------------------------- scene


@dataclass
class _RealParcel:
    id: str
    center: np.ndarray  # ground frame
    size: np.ndarray
    yaw: float  # rad, ground frame
    base: float  # above the floor
    surface: Surface
    marks: TopMarks | None
    bulge: float

    @property
    def top(self) -> float:
        return self.base + self.size[2]


def build(spec: SceneSpec, seed: int) -> SimulatedScene:
    """Build and render one scene."""
    rng = np.random.default_rng(seed)
    model = nominal_model(spec, rng, pallet_id=f"SIM-{spec.scenario.upper()}-{seed}")
    pose = _camera_pose(spec, rng)
    pallet_xy = rng.uniform(-spec.offset_mm, spec.offset_mm, 2)
    pallet_yaw = np.radians(rng.uniform(-spec.offset_deg, spec.offset_deg))
    deck = model.pallet.height_mm

    def to_ground(p: np.ndarray) -> np.ndarray:
        return rotation_2d(pallet_yaw) @ (p - np.array([600.0, 400.0])) + pallet_xy

    real = [
        _RealParcel(
            p.id,
            to_ground(np.asarray(p.center_mm)) + rng.normal(0, spec.jitter_mm, 2),
            np.asarray(p.size_mm) + np.clip(rng.normal(0, spec.size_error_mm, 3), -8, 8),
            pallet_yaw + np.radians(p.yaw_deg + rng.normal(0, spec.jitter_deg)),
            deck + p.base_mm,
            BROWN if p.size_mm[2] == BROWN_SIZE[2] else WHITE,
            _marks(spec.tape, p.size_mm, rng),
            rng.uniform(0, spec.bulge_mm),
        )
        for p in model.parcels
    ]
    _separate(real, fixed=set())
    target: str | None = None
    verdict, reasons = "OK", cast(tuple[str, ...], ())
    extra: list[Box] = []
    cylinders: list[Cylinder] = []
    top_layer = [r for r in real if r.base == max(q.base for q in real)]
    if spec.scenario == "shift":
        target_p = _border_parcel(top_layer, spec.shift_axis, rng)
        axis = 0 if spec.shift_axis == "x" else 1
        outward = _outward(target_p, top_layer)
        step = np.zeros(2)
        step[axis] = np.sign(outward[axis]) or 1.0
        target_p.center = target_p.center + step * spec.shift_mm
        _push_clear(target_p, real, outward)
        target = target_p.id
    elif spec.scenario == "rotate":
        target_p = _border_parcel(top_layer, "xy", rng)
        target_p.yaw += np.radians(spec.rotate_deg) * rng.choice([-1.0, 1.0])
        _push_clear(target_p, real, _outward(target_p, top_layer))
        target = target_p.id
    elif spec.scenario == "missing":
        target_p = top_layer[int(rng.integers(len(top_layer)))]
        real.remove(target_p)
        target, verdict, reasons = target_p.id, "NOK", ("PARCEL_MISSING",)
    elif spec.scenario == "missing_layer":
        for r in top_layer:
            real.remove(r)
        verdict, reasons = "NOK", ("PARCEL_MISSING",)
    elif spec.scenario == "extra":
        host = top_layer[int(rng.integers(len(top_layer)))]
        extra.append(
            Box(
                tuple(host.center + rng.normal(0, 30, 2)),
                (380.0, 280.0, 280.0),
                host.yaw + rng.uniform(-0.3, 0.3),
                host.top,
                BROWN,
            )
        )
        verdict, reasons = "NOK", ("UNEXPECTED_OBJECT",)
    elif spec.scenario == "foreign_load":
        host = top_layer[int(rng.integers(len(top_layer)))]
        _foreign(host.center + rng.normal(0, 40, 2), host.top, rng, extra, cylinders)
        verdict, reasons = "NOK", ("UNEXPECTED_OBJECT",)
    elif spec.scenario == "foreign_deck":
        # Empty one end of the pallet (in the model too), then put an object there.
        gone = {p.id for p in model.parcels if p.center_mm[0] > 650}
        model = model.without(sorted(gone))
        real = [r for r in real if r.id not in gone]
        spot = to_ground(np.array([950.0, 400.0])) + rng.normal(0, 40, 2)
        _foreign(spot, deck, rng, extra, cylinders)
        verdict, reasons = "NOK", ("UNEXPECTED_OBJECT",)
    elif spec.scenario == "partial":
        order = rng.permutation(len(top_layer))[: spec.picked]
        gone = {top_layer[int(k)].id for k in order}
        model = model.without(sorted(gone))
        real = [r for r in real if r.id not in gone]
    elif spec.scenario != "clean":
        raise ValueError(f"unknown scenario {spec.scenario!r}; choose from {SCENARIOS}")

    parcel_boxes = {
        r.id: Box(tuple(r.center), tuple(r.size), r.yaw, r.base, r.surface, r.marks, r.bulge)
        for r in real
    }
    scene_g = Scene(
        boxes=tuple(_pallet_boxes(to_ground, pallet_yaw))
        + tuple(parcel_boxes.values())
        + tuple(extra),
        cylinders=tuple(cylinders),
    )
    frame = render(_to_world(scene_g, pose), spec.camera, pose, spec.pmd, rng)
    truth_parcels: dict[str, dict[str, Any]] = {p.id: {"present": False} for p in model.parcels}
    for r in real:
        if r.id in truth_parcels:
            truth_parcels[r.id] = {
                "present": True,
                "x_mm": float(r.center[0]),
                "y_mm": float(r.center[1]),
                "z_mm": float(r.top),
                "yaw_deg": float(wrap_half_turn_deg(np.degrees(r.yaw))),
            }
    truth = Truth(
        spec,
        seed,
        verdict,
        reasons,
        truth_parcels,
        target,
        {
            "x_mm": float(pallet_xy[0]),
            "y_mm": float(pallet_xy[1]),
            "yaw_deg": float(np.degrees(pallet_yaw)),
        },
    )
    return SimulatedScene(
        replace(frame, source=f"<sim {spec.scenario} seed {seed}>"),
        model,
        truth,
        scene_g,
        pose,
        parcel_boxes,
    )


def rerender(scene: SimulatedScene, removed: Collection[str], rng: np.random.Generator) -> Frame:
    """A new frame of ``scene`` with the parcels ``removed`` taken away (fresh sensor noise)."""
    if scene.pose is None:
        raise ValueError("this scene was not made by build(); it cannot be rendered again")
    gone = {id(scene.parcel_boxes[p]) for p in removed if p in scene.parcel_boxes}
    world = replace(scene.world, boxes=tuple(b for b in scene.world.boxes if id(b) not in gone))
    spec = scene.truth.spec
    frame = render(_to_world(world, scene.pose), spec.camera, scene.pose, spec.pmd, rng)
    return replace(frame, source=scene.frame.source)


def _camera_pose(spec: SceneSpec, rng: np.random.Generator) -> CameraPose:
    split = rng.uniform(0, 2 * np.pi)
    return CameraPose(
        height_mm=spec.camera_height_mm,
        tilt_x_deg=spec.tilt_deg * np.cos(split),
        tilt_y_deg=spec.tilt_deg * np.sin(split),
    )


def _marks(
    tape: str, size: tuple[float, float, float], rng: np.random.Generator
) -> TopMarks | None:
    if tape == "none":
        return None
    label = None
    if tape == "heavy" or rng.random() < 0.3:
        label = (
            rng.uniform(-0.25, 0.25) * size[0],
            rng.uniform(-0.25, 0.25) * size[1],
            100.0,
            70.0,
        )
    if tape == "heavy":
        return TopMarks(tape_width_mm=75.0, cross_tape=True, label=label)
    return TopMarks(tape_width_mm=50.0, label=label)


def _border_parcel(layer: list[_RealParcel], axis: str, rng: np.random.Generator) -> _RealParcel:
    """A parcel on the outside of its layer along ``axis`` ("x", "y" or "xy": a corner)."""
    centre = np.mean([r.center for r in layer], axis=0)
    dist = np.abs(np.array([r.center for r in layer]) - centre)
    extreme = dist >= dist.max(axis=0) - 30.0  # within jitter of the outermost
    if axis == "x":
        ok = extreme[:, 0]
    elif axis == "y":
        ok = extreme[:, 1]
    else:
        ok = extreme[:, 0] & extreme[:, 1]
        if not ok.any():
            ok = extreme[:, 0] | extreme[:, 1]
    border = [r for r, good in zip(layer, ok, strict=True) if good]
    return border[int(rng.integers(len(border)))]


def _outward(parcel: _RealParcel, layer: list[_RealParcel]) -> np.ndarray:
    """Unit vector from the layer's centre towards the parcel."""
    away = parcel.center - np.mean([r.center for r in layer], axis=0)
    return away / (np.linalg.norm(away) or 1.0)


def _push_clear(moving: _RealParcel, parcels: list[_RealParcel], outward: np.ndarray) -> None:
    """Move one parcel out of its layer's way, the shortest of a few outward ways (in place).

    A parcel knocked out of place pushes itself clear of its neighbours: it
    slides outward along x, along y, or along ``outward``, whichever is
    shortest; the neighbours stay where they are.
    """
    others = [o for o in parcels if o is not moving and abs(o.base - moving.base) <= 1.0]

    def depth(center: np.ndarray) -> float:
        return max(
            (
                float(
                    rect_penetration(
                        center, moving.size[:2], moving.yaw, o.center, o.size[:2], o.yaw
                    )
                )
                for o in others
            ),
            default=0.0,
        )

    ways = [
        np.array([np.sign(outward[0]) or 1.0, 0.0]),
        np.array([0.0, np.sign(outward[1]) or 1.0]),
        outward / (np.linalg.norm(outward) or 1.0),
    ]
    best: np.ndarray | None = None
    for way in ways:
        center = moving.center.copy()
        for _ in range(400):
            d = depth(center)
            if d <= 0.0:
                break
            center = center + way * min(d + 0.5, 20.0)
        if depth(center) <= 0.0 and (
            best is None
            or np.linalg.norm(center - moving.center) < np.linalg.norm(best - moving.center)
        ):
            best = center
    if best is not None:
        moving.center = best


def _foreign(
    center: np.ndarray,
    base: float,
    rng: np.random.Generator,
    boxes: list[Box],
    cylinders: list[Cylinder],
) -> None:
    if rng.random() < 0.5:
        boxes.append(
            Box(
                tuple(center),
                (rng.uniform(120, 250), rng.uniform(100, 200), rng.uniform(100, 250)),
                rng.uniform(0, np.pi),
                base,
                Surface(rng.uniform(0.2, 0.9)),
            )
        )
    else:
        cylinders.append(
            Cylinder(
                tuple(center),
                rng.uniform(45, 90),
                rng.uniform(150, 300),
                base,
                Surface(rng.uniform(0.2, 0.9)),
            )
        )


def _separate(parcels: list[_RealParcel], fixed: set[str], rounds: int = 200) -> None:
    """Push overlapping parcels of one layer apart until none interpenetrate (in place).

    Parcels in ``fixed`` do not move; the others are pushed away from their
    neighbours along the line between the centres.
    """
    for _ in range(rounds):
        moved = False
        for i, a in enumerate(parcels):
            for b in parcels[i + 1 :]:
                if abs(a.base - b.base) > 1.0:
                    continue
                depth = float(
                    rect_penetration(a.center, a.size[:2], a.yaw, b.center, b.size[:2], b.yaw)
                )
                if depth <= 0.0:
                    continue
                away = b.center - a.center
                away = away / (np.linalg.norm(away) or 1.0)
                step = depth + 0.5
                if a.id in fixed and b.id in fixed:
                    continue
                if a.id in fixed:
                    b.center = b.center + away * step
                elif b.id in fixed:
                    a.center = a.center - away * step
                else:
                    a.center = a.center - away * step / 2
                    b.center = b.center + away * step / 2
                moved = True
        if not moved:
            return


def _pallet_boxes(to_ground, yaw: float) -> list[Box]:  # type: ignore[no-untyped-def]
    """A euro pallet (EPAL): 5 top boards, 3 cross boards, 9 blocks, 3 bottom boards."""
    boxes = []
    widths = [145.0, 100.0, 145.0, 100.0, 145.0]
    gap = (800.0 - sum(widths)) / 4
    y = 0.0
    for w in widths:
        boxes.append((np.array([600.0, y + w / 2]), (1200.0, w, 22.0), 122.0))
        y += w + gap
    for x in (72.5, 600.0, 1127.5):
        boxes.append((np.array([x, 400.0]), (145.0, 800.0, 22.0), 100.0))
        for yb in (72.5, 400.0, 727.5):
            boxes.append((np.array([x, yb]), (145.0, 145.0 if yb != 400.0 else 100.0, 78.0), 22.0))
    for yb, w in ((72.5, 145.0), (400.0, 100.0), (727.5, 145.0)):
        boxes.append((np.array([600.0, yb]), (1200.0, w, 22.0), 0.0))
    return [Box(tuple(to_ground(c)), s, yaw, base, WOOD) for c, s, base in boxes]


def _to_world(scene: Scene, pose: CameraPose) -> Scene:
    """Move a scene given in the ground frame into the simulator's world frame."""
    rot, origin = pose.ground_frame()
    gamma = float(np.arctan2(rot[0, 1], rot[0, 0]))  # ground x axis angle in the world
    r2 = rotation_2d(gamma)

    def point(c: tuple[float, ...]) -> tuple[float, float]:
        w = r2 @ np.asarray(c[:2]) + origin[:2]
        return float(w[0]), float(w[1])

    return Scene(
        boxes=tuple(replace(b, center=point(b.center), yaw=b.yaw + gamma) for b in scene.boxes),
        cylinders=tuple(replace(c, center=point(c.center)) for c in scene.cylinders),
        floor=scene.floor,
    )
