"""The vt dataset file, format version 1: every field with its dtype, shape and unit.

One HDF5 file per dataset, columnar: a whole column loads in one read and a sample is one index.
Shapes use symbolic sizes: ``N`` samples, ``C`` mass configurations, ``O`` objects, ``H``/``W``
image rows/columns. This module is the single place where field names live; readers, writers,
converters and the simulator all refer to these constants.
"""

from __future__ import annotations

from dataclasses import dataclass

FORMAT_VERSION = 1
IMAGE_SIZE = 88  # px; the paper resizes every image to 88x88 (section III-A)
MASK_RADIUS_PX = 5  # exploration region: a disk of radius 5 px around the point (section III-A)

SOURCES = ("sim", "ycbusr", "mcap")

ACTIONS = ("grasp", "push")
ACTION_GRASP = 0
ACTION_PUSH = 1
GRASP_OUTCOMES = ("fail", "stable")
PUSH_OUTCOMES = ("mixed", "translate", "cw", "ccw")
OUTCOMES = {ACTION_GRASP: GRASP_OUTCOMES, ACTION_PUSH: PUSH_OUTCOMES}

# Affordances are derived from (action, outcome), never stored. Order fixes the one-hot index.
AFFORDANCES = ("grasp", "push_translate", "push_cw", "push_ccw")
# affordance -> (action it applies to, outcome that counts as success)
AFFORDANCE_RULES = {
    "grasp": (ACTION_GRASP, 1),
    "push_translate": (ACTION_PUSH, 1),
    "push_cw": (ACTION_PUSH, 2),
    "push_ccw": (ACTION_PUSH, 3),
}

FT_COMPONENTS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")  # N, N, N, N·m, N·m, N·m
N_TACTILE_FRAMES = 3  # contact, mid, end
TACTILE_FRAMES = ("contact", "mid", "end")
N_TAXELS = 16  # 4x4, row-major from the top-left
TACTILE_DIM = 3 * N_TAXELS  # (x, y, z) per taxel

# Root attributes.
ATTR_FORMAT = "vt_format"
ATTR_NAME = "name"
ATTR_SOURCE = "source"
ATTR_CREATED = "created_utc"
ATTR_VERSION = "vt_version"
ATTR_PROVENANCE = "provenance"
ATTR_AFFORDANCES = "affordances"
ROOT_ATTRS = (
    ATTR_FORMAT,
    ATTR_NAME,
    ATTR_SOURCE,
    ATTR_CREATED,
    ATTR_VERSION,
    ATTR_PROVENANCE,
    ATTR_AFFORDANCES,
)

# JSON {field path: sha256 hex, "attributes": sha256 hex}: a digest of every field's values and
# one of the root attributes (and the objects' cells), written with the file, checked on read.
ATTR_CHECKSUMS = "checksums"
CHECKSUM_ATTRIBUTES_KEY = "attributes"

OBJECTS_CELLS_ATTR = "cells"  # JSON attribute on /objects/name: {object: [[col, row], ...]}


@dataclass(frozen=True)
class Field:
    """One dataset in the file: where it lives, its dtype, its shape and its unit."""

    path: str
    dtype: str  # numpy dtype name, or "str" for UTF-8 strings
    shape: tuple[str | int, ...]  # symbolic sizes N, C, O, H, W or fixed ints
    unit: str
    doc: str
    required: bool = True


OBJECT_NAME = Field("/objects/name", "str", ("O",), "", 'object name, e.g. "T", "long_L"')
CONFIG_OBJECT = Field("/configs/object", "int16", ("C",), "", "index into /objects")
CONFIG_NAME = Field("/configs/name", "str", ("C",), "", 'configuration name, e.g. "T/w2"')
CONFIG_COM = Field(
    "/configs/com",
    "float32",
    ("C", 2),
    "m",
    "true centre of mass in the object frame; NaN if unknown",
)
IMAGE = Field("/samples/image", "uint8", ("N", "H", "W", 3), "", "RGB image, one per chunk")
CONFIG = Field("/samples/config", "int16", ("N",), "", "index into /configs")
ACTION = Field("/samples/action", "int8", ("N",), "", "0 grasp, 1 push")
POINT = Field(
    "/samples/point", "float32", ("N", 2), "px", "manipulation location, x = column, y = row"
)
ANGLE = Field(
    "/samples/angle", "float32", ("N",), "rad", "gripper closing axis (grasp) or push direction"
)
OUTCOME = Field(
    "/samples/outcome",
    "int8",
    ("N",),
    "",
    "grasp: 0 fail, 1 stable; push: 0 mixed, 1 translate, 2 cw, 3 ccw",
)
FT = Field(
    "/samples/ft",
    "float32",
    ("N", 6),
    "N, N·m",
    "Fx Fy Fz [N], Tx Ty Tz [N·m], tared; NaN where not recorded",
)
TACTILE = Field(
    "/samples/tactile",
    "float32",
    ("N", N_TACTILE_FRAMES, TACTILE_DIM),
    "N",
    "frames (contact, mid, end) x 4x4 taxels row-major x (x, y, z), baseline-subtracted;"
    " NaN if absent",
)
MASK = Field(
    "/samples/mask",
    "uint8",
    ("N", "H", "W"),
    "",
    "exploration region as recorded by the source (0/1)",
    required=False,
)
POSE = Field(
    "/samples/pose", "float32", ("N", 3), "px, px, rad", "object pose in the image (x, y, theta)"
)

FIELDS = (
    OBJECT_NAME,
    CONFIG_OBJECT,
    CONFIG_NAME,
    CONFIG_COM,
    IMAGE,
    CONFIG,
    ACTION,
    POINT,
    ANGLE,
    OUTCOME,
    FT,
    TACTILE,
    MASK,
    POSE,
)
SAMPLE_FIELDS = tuple(f for f in FIELDS if f.path.startswith("/samples/"))
