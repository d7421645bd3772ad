"""The two simulator profiles and every calibration parameter, in one documented place.

A :class:`Profile` is a frozen dataclass tree: the brick the objects are built from, the objects
(polyominoes) and their hidden-weight configurations, the gripper (two-finger or suction), the
push, the sensors and the camera, and the sample counts. The whole tree is written into the
dataset's provenance (:func:`profile_to_dict`) and read back by :func:`profile_from_dict`, so a
file carries the physics that made it.

Calibration, not tuning: every number below is a property of a real part (brick sizes and
masses, the Robotiq 2F-85 stroke and force range, the XELA uSkin XR1944 taxel pitch, F/T noise
of the order of the Robotiq FT 300's), a physically plausible range (friction coefficients,
vacuum level), or an assumption where the real setups are not published (the hidden weights, the
YCBUSR cubes and cup), chosen within what is physical so that the measured rates match the
published ones; the comment beside each says where it comes from. The success rates are measured,
never forced (``vt info`` on the generated file, and the data cards).

Units: SI (m, kg, N, N·m, Pa, s, rad) unless a name says otherwise (``_px``, ``_dn``).

Frames (used throughout :mod:`vtdata.sim`):

* image frame: x = column (right), y = row (down), z into the table; pixel (row r, column c)
  has its centre at (x, y) = (c, r). A positive angle turns +x towards +y, which is *clockwise*
  as seen in the top-down image; push labels ``cw``/``ccw`` are as seen in the image.
* object frame: metres, x along the cell columns, y along the cell rows, origin at the object's
  area centroid (its visual centre), so a pose (x_px, y_px, theta) maps an object point p to
  ``(x_px, y_px) + R(theta) p / m_per_px``.
* tool frame (F/T and tactile): x along the gripper's closing axis (grasp) or the push
  direction (push), both at the sample's ``angle`` in the image frame; y = z × x; z down along
  the approach. The wrench is the external wrench on the tool, tared before contact.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any

from vtdata.errors import VtDataError

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class BrickSpec:
    """The square building brick every cell of an object is made of."""

    name: str
    pitch_m: float  # cell edge length (square footprint)
    height_m: float  # side-face height (what a finger pad touches)
    mass_kg: float  # one empty brick
    hollow_m3: float  # free volume inside one brick, where a hidden weight goes
    studs: bool  # studs visible on the top face (render only)
    stud_diameter_m: float
    source: str  # where the numbers come from


@dataclass(frozen=True)
class ObjectSpec:
    """A planar object: a polyomino of brick cells (col, row), with one colour."""

    name: str
    cells: tuple[tuple[int, int], ...]
    color_rgb: tuple[int, int, int]


@dataclass(frozen=True)
class ConfigSpec:
    """A mass configuration: one hidden weight of ``Profile.hidden_weight_kg`` in each listed cell
    (indices into the object's ``cells``). The image does not change with the configuration."""

    name: str
    object: str
    weight_cells: tuple[int, ...]


@dataclass(frozen=True)
class TwoFingerParams:
    """Robotiq 2F-85 parallel gripper with XELA uSkin XR1944 pads (paper section II)."""

    stroke_m: float = 0.085  # 2F-85 maximum opening
    pad_width_m: float = 0.0188  # XR1944 active area: 4 taxels x 4.7 mm (what touches)
    finger_width_m: float = 0.024  # fingertip with the sensor module (what must clear the object)
    pad_height_m: float = 0.0188
    pad_clearance_m: float = 0.008  # pads' lower edge above the table: a margin against scraping
    grip_force_n: tuple[float, float] = (20.0, 22.0)  # 2F-85 lowest force setting (20 N), +10 %
    mu_pad: tuple[float, float] = (0.28, 0.42)  # elastomer skin on glossy ABS, per trial
    mu_kinetic_ratio: float = 0.8  # kinetic / static friction while slipping
    min_contact_m: float = 0.002  # a pad touching less than this of a face slips off
    touch_stop_n: float = 5.0  # arm stops when a descending finger lands on the object
    tool_length_m: float = 0.20  # FT 300 origin to pad centre (2F-85 + coupling)
    # The closing axis in the image frame (rad, x = column). The camera rides on the hand and the
    # agent moves without turning (paper III-B), so every grasp closes along this one axis and
    # the object's orientation is what varies; 0 (along the image rows) is kept by both flips.
    closing_axis_rad: float = 0.0


@dataclass(frozen=True)
class SuctionParams:
    """A single bellows suction cup (YCBUSR, Veres et al. 2020)."""

    cup_radius_m: float = 0.010  # 20 mm flat cup
    vacuum_pa: tuple[float, float] = (65e3, 80e3)  # multi-stage ejector / pump, per trial
    # Rigid-rim tipping capacity is (F_vac - m g) r; a lip lifts and leaks a little before the
    # rim load concentrates at one point, which this factor expresses (1 = rigid rim; a flat,
    # stiff-lipped cup is close to it, a soft bellows far below it).
    lip_factor: float = 0.9
    tool_length_m: float = 0.15  # F/T origin to cup lip


@dataclass(frozen=True)
class PushParams:
    """Quasi-static point push with the gripper's sensorised fingertip."""

    distance_m: float = 0.040  # push distance d
    n_steps: int = 40  # midpoint steps over d (labels agree with 160 steps on 99.9 %)
    mu_table: tuple[float, float] = (0.25, 0.40)  # ABS on the table laminate, per trial
    mu_pusher: tuple[float, float] = (0.30, 0.70)  # fingertip skin on ABS, per trial
    # The push direction is a function of the point: the inward normal of the face it touches.
    rotation_tol_rad: float = math.radians(5.0)  # below this the push "translates"
    beta: float = 0.5  # paper section II: rotation if the CoM moves less than beta d
    patch_m: float = 0.004  # fingertip contact patch edge (on the pad)
    tool_length_m: float = 0.20


@dataclass(frozen=True)
class FTParams:
    """Wrist force/torque sensor, Gaussian noise of the order of a Robotiq FT 300's."""

    force_noise_n: float = 0.08
    torque_noise_nm: float = 0.004


@dataclass(frozen=True)
class TactileParams:
    """XELA uSkin XR1944: 4x4 taxels, each (x, y, z) force; frames at contact, mid and end."""

    pitch_m: float = 0.0047
    n_sub: int = 4  # integration sub-samples per taxel and axis
    blur_m: float = 0.0012  # elastomer spreading (Gaussian sigma)
    # reading = C @ (shear_x, shear_y, normal): cross-axis coupling of the magnetic taxels
    coupling: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.03, 0.06),
        (0.03, 1.0, 0.06),
        (0.02, 0.02, 1.0),
    )
    saturation_normal_n: float = 6.0  # soft (tanh) saturation per taxel
    saturation_shear_n: float = 3.0
    noise_n: float = 0.01  # per axis and frame
    drift_n_per_s: float = 0.02  # per-trial baseline drift rate (sd), after taring
    frame_times_s: tuple[float, float, float] = (0.3, 0.7, 1.2)  # since the tare window


@dataclass(frozen=True)
class CameraParams:
    """Top-down camera, rendered straight at the dataset's image size."""

    image_size: int = 88
    m_per_px: float = 0.0025
    supersample: int = 4  # anti-aliasing
    table_rgb: tuple[int, int, int] = (182, 176, 166)
    vignette: float = 0.12  # brightness loss in the corners
    light_offset_px: tuple[float, float] = (1.2, 1.6)  # shadow offset (x, y)
    shadow_strength: float = 0.35
    shadow_blur_px: float = 1.2
    seam_darkening: float = 0.35  # visible joints between bricks
    noise_dn: float = 2.5  # per pixel and channel (sd, 8-bit counts)
    gain_sd: float = 0.03  # per-image exposure gain


@dataclass(frozen=True)
class Profile:
    """One built-in dataset: objects, configurations, physics, sensors, camera and counts."""

    name: str
    description: str
    brick: BrickSpec
    hidden_weight_kg: float
    hidden_weight_source: str
    objects: tuple[ObjectSpec, ...]
    configs: tuple[ConfigSpec, ...]
    n_grasp: int  # grasp samples at scale 1
    n_push: int  # push samples at scale 1
    ft: FTParams
    camera: CameraParams
    grasp: TwoFingerParams | None = None
    suction: SuctionParams | None = None
    push: PushParams | None = None
    tactile: TactileParams | None = None
    gravity_m_s2: float = GRAVITY_M_S2

    def object_index(self, name: str) -> int:
        for i, o in enumerate(self.objects):
            if o.name == name:
                return i
        raise VtDataError(
            f"profile {self.name}: no object {name!r}; objects are "
            + ", ".join(o.name for o in self.objects)
        )

    def config_index(self, name: str) -> int:
        for i, c in enumerate(self.configs):
            if c.name == name:
                return i
        raise VtDataError(
            f"profile {self.name}: no configuration {name!r}; configurations are "
            + ", ".join(c.name for c in self.configs)
        )


# --------------------------------------------------------------------------------------------
# Bricks and weights

# LEGO DUPLO 2x2 brick (part 3437): twice a LEGO brick in every dimension, 31.8 mm pitch,
# 19.2 mm body height. Mass from its ABS shell (1.05 g/cm³): top 1.6 mm, walls 1.5 mm, four
# tubular studs and one bottom tube, about 6.3 cm³.
DUPLO_2X2 = BrickSpec(
    name="duplo_2x2",
    pitch_m=0.0318,
    height_m=0.0192,
    mass_kg=0.0066,
    hollow_m3=12.2e-6,
    studs=True,
    stud_diameter_m=0.0094,
    source="LEGO DUPLO 2x2 brick 3437: 31.8 mm pitch, 19.2 mm high; ABS shell about 6.3 cm³",
)

# A 3D-printed hollow cube with a lid: 50 mm, 2 mm PLA walls (1.24 g/cm³), about 27.7 cm³ of
# plastic; its 46 mm cavity takes a standard calibration weight.
PRINTED_CUBE_50 = BrickSpec(
    name="printed_cube_50",
    pitch_m=0.050,
    height_m=0.050,
    mass_kg=0.034,
    hollow_m3=97.3e-6,
    studs=False,
    stud_diameter_m=0.0,
    source="3D-printed PLA cube, 50 mm, 2 mm walls (about 27.7 cm³ of PLA) with a 46 mm cavity",
)

# A DUPLO hollow filled with lead: 12.2 cm³ x 11.34 g/cm³ = 138 g (the authors' weights are
# not published; a full hollow is the heaviest weight that stays hidden).
VTGP_WEIGHT_KG = 0.138
# A stainless OIML 100 g calibration weight (24 mm x 28 mm) fits the printed cube's cavity.
YCBUSR_WEIGHT_KG = 0.100


# --------------------------------------------------------------------------------------------
# sim-vtgp: the authors' grasp + push set (paper section IV-B): I, i, T, L, X, 3 configs each

_VTGP_OBJECTS = (
    ObjectSpec("I", ((0, 0), (1, 0), (2, 0), (3, 0), (4, 0)), (196, 40, 36)),
    ObjectSpec("i", ((0, 0), (1, 0), (2, 0)), (30, 90, 180)),
    ObjectSpec("T", ((0, 0), (1, 0), (2, 0), (1, 1), (1, 2)), (235, 190, 30)),
    ObjectSpec("L", ((0, 0), (0, 1), (0, 2), (1, 2)), (40, 150, 70)),
    ObjectSpec("X", ((1, 0), (0, 1), (1, 1), (2, 1), (1, 2)), (230, 120, 30)),
)

_VTGP_CONFIGS = (
    ConfigSpec("I/w0", "I", (0,)),  # one end
    ConfigSpec("I/w1", "I", (1,)),  # off centre
    ConfigSpec("I/w0+4", "I", (0, 4)),  # both ends: balanced but heavy
    ConfigSpec("i/w0", "i", (0,)),
    ConfigSpec("i/w1", "i", (1,)),  # centre
    ConfigSpec("i/w0+1", "i", (0, 1)),
    ConfigSpec("T/w0", "T", (0,)),  # bar end
    ConfigSpec("T/w1", "T", (1,)),  # junction, on the symmetry axis
    ConfigSpec("T/w4", "T", (4,)),  # stem end, on the symmetry axis
    ConfigSpec("L/w0", "L", (0,)),  # top of the long arm
    ConfigSpec("L/w2", "L", (2,)),  # corner
    ConfigSpec("L/w3", "L", (3,)),  # foot
    ConfigSpec("X/w2", "X", (2,)),  # centre
    ConfigSpec("X/w0", "X", (0,)),  # one arm
    ConfigSpec("X/w0+2+4", "X", (0, 2, 4)),  # a heavy bar through the centre (447 g)
)

SIM_VTGP = Profile(
    name="sim-vtgp",
    description=(
        "KUKA iiwa + Robotiq 2F-85 with XELA XR1944 pads + Robotiq FT 300, top-down camera; "
        "objects I, i, T, L, X of DUPLO bricks with hidden weights, 3 configurations each; "
        "two-finger grasps and point pushes (paper section IV-B)"
    ),
    brick=DUPLO_2X2,
    hidden_weight_kg=VTGP_WEIGHT_KG,
    hidden_weight_source="lead filling a DUPLO hollow: 12.2 cm³ x 11.34 g/cm³ = 138 g",
    objects=_VTGP_OBJECTS,
    configs=_VTGP_CONFIGS,
    n_grasp=2442,
    n_push=3234,
    ft=FTParams(),
    camera=CameraParams(m_per_px=0.0025, table_rgb=(178, 172, 160)),
    grasp=TwoFingerParams(),
    push=PushParams(),
    tactile=TactileParams(),
)


# --------------------------------------------------------------------------------------------
# sim-ycbusr: YCBUSR (Veres et al. 2020): 9 classes, suction-cup grasps, F/T only

_YCBUSR_OBJECTS = (
    ObjectSpec("square", ((0, 0), (1, 0), (0, 1), (1, 1)), (200, 60, 50)),
    ObjectSpec("short_L", ((0, 0), (0, 1), (1, 1)), (60, 120, 200)),
    ObjectSpec("long_L", ((0, 0), (0, 1), (0, 2), (0, 3), (1, 3)), (70, 170, 90)),
    ObjectSpec("T", ((0, 0), (1, 0), (2, 0), (1, 1)), (230, 180, 40)),
    ObjectSpec("I", ((0, 0), (1, 0), (2, 0), (3, 0)), (150, 80, 170)),
    ObjectSpec("d", ((1, 0), (1, 1), (0, 1), (1, 2), (0, 2)), (230, 120, 40)),
    ObjectSpec("banana", ((0, 0), (0, 1), (1, 1), (2, 1), (3, 1), (3, 0)), (240, 220, 80)),
    ObjectSpec("F", ((1, 0), (2, 0), (0, 1), (1, 1), (1, 2)), (90, 190, 200)),
    # The ninth class (not named in the paper): the Z tetromino, the only point-symmetric
    # shape of the set, so that its CoM shifts cannot be read from a mirror axis.
    ObjectSpec("Z", ((0, 0), (1, 0), (1, 1), (2, 1)), (160, 160, 160)),
)

# Paper section IV-A: square and short_L uniform in the figure, T/I/d/banana one weight,
# F and long_L two weights; every class gets a uniform and three weighted configurations.
_YCBUSR_CONFIGS = (
    ConfigSpec("square/uniform", "square", ()),
    ConfigSpec("square/w0", "square", (0,)),
    ConfigSpec("square/w3", "square", (3,)),
    ConfigSpec("square/w0+1", "square", (0, 1)),
    ConfigSpec("short_L/uniform", "short_L", ()),
    ConfigSpec("short_L/w0", "short_L", (0,)),
    ConfigSpec("short_L/w1", "short_L", (1,)),
    ConfigSpec("short_L/w2", "short_L", (2,)),
    ConfigSpec("long_L/uniform", "long_L", ()),
    ConfigSpec("long_L/w0+1", "long_L", (0, 1)),
    ConfigSpec("long_L/w3+4", "long_L", (3, 4)),
    ConfigSpec("long_L/w0+4", "long_L", (0, 4)),
    ConfigSpec("T/uniform", "T", ()),
    ConfigSpec("T/w1", "T", (1,)),
    ConfigSpec("T/w3", "T", (3,)),
    ConfigSpec("T/w0", "T", (0,)),
    ConfigSpec("I/uniform", "I", ()),
    ConfigSpec("I/w0", "I", (0,)),
    ConfigSpec("I/w1", "I", (1,)),
    ConfigSpec("I/w3", "I", (3,)),
    ConfigSpec("d/uniform", "d", ()),
    ConfigSpec("d/w0", "d", (0,)),
    ConfigSpec("d/w2", "d", (2,)),
    ConfigSpec("d/w3", "d", (3,)),
    ConfigSpec("banana/uniform", "banana", ()),
    ConfigSpec("banana/w0", "banana", (0,)),
    ConfigSpec("banana/w2", "banana", (2,)),
    ConfigSpec("banana/w5", "banana", (5,)),
    ConfigSpec("F/uniform", "F", ()),
    ConfigSpec("F/w0+1", "F", (0, 1)),
    ConfigSpec("F/w2+4", "F", (2, 4)),
    ConfigSpec("F/w1+4", "F", (1, 4)),
    ConfigSpec("Z/uniform", "Z", ()),
    ConfigSpec("Z/w0", "Z", (0,)),
    ConfigSpec("Z/w1", "Z", (1,)),
    ConfigSpec("Z/w0+1", "Z", (0, 1)),
)

SIM_YCBUSR = Profile(
    name="sim-ycbusr",
    description=(
        "YCBUSR-like set (Veres et al. 2020): 9 polyomino classes of 50 mm hollow cubes with "
        "hidden calibration weights, 4 configurations each; single suction-cup grasps; wrist F/T "
        "only (no tactile)"
    ),
    brick=PRINTED_CUBE_50,
    hidden_weight_kg=YCBUSR_WEIGHT_KG,
    hidden_weight_source="stainless OIML 100 g calibration weight in the cube's cavity",
    objects=_YCBUSR_OBJECTS,
    configs=_YCBUSR_CONFIGS,
    n_grasp=2868,
    n_push=0,
    ft=FTParams(),
    camera=CameraParams(m_per_px=0.0035, table_rgb=(120, 122, 128)),
    suction=SuctionParams(),
)

PROFILE_REGISTRY: dict[str, Profile] = {p.name: p for p in (SIM_YCBUSR, SIM_VTGP)}
PROFILES = ("sim-ycbusr", "sim-vtgp")


def get_profile(name: str) -> Profile:
    """The built-in profile called ``name``; raises :class:`VtDataError` listing the names."""
    try:
        return PROFILE_REGISTRY[name]
    except KeyError:
        raise VtDataError(
            f"unknown simulator profile {name!r}: expected one of {', '.join(PROFILES)}"
        ) from None


# --------------------------------------------------------------------------------------------
# Provenance round trip


def profile_to_dict(profile: Profile) -> dict[str, Any]:
    """The whole parameter tree as JSON-able data (tuples become lists in JSON)."""
    return dataclasses.asdict(profile)


def _tuplify(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_tuplify(v) for v in value)
    return value


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise VtDataError(f"provenance {where}: expected an object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise VtDataError(f"provenance {where}: unknown keys {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name in names & set(data):
        kwargs[name] = _convert(hints[name], data[name], f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise VtDataError(f"provenance {where}: {e}") from None


def _convert(hint: Any, value: Any, where: str) -> Any:
    if value is None:
        return None
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)  # type: ignore[arg-type]
    if origin is tuple and args and dataclasses.is_dataclass(args[0]):
        return tuple(_build(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))  # type: ignore[arg-type]
    for a in args:  # X | None
        if dataclasses.is_dataclass(a):
            return _build(a, value, where)  # type: ignore[arg-type]
    return _tuplify(value)


def profile_from_dict(data: dict[str, Any]) -> Profile:
    """Rebuild a :class:`Profile` from :func:`profile_to_dict` output (e.g. a file's provenance).

    Raises :class:`VtDataError` on unknown or missing keys.
    """
    profile = _build(Profile, data, "parameters")
    assert isinstance(profile, Profile)
    return profile
