"""The simulated e-bike assembly cell (paper §VI-A): Panda, platform, station, container, cap, peg.

World frame ``g``: origin at the robot base, x forward, y to the robot's left, z up, metres. The cell:

====================  ==========================================================================
inspection platform   box, top at z = 0.04, x ∈ [0.38, 0.62], y ∈ [−0.16, 0.16]; its left (+y) and
                      right (−y) edges are where caps are re-oriented, translated to and side-grasped
assembly station      block at (0.30, −0.42), top z = 0.07, with a square hole (half-width 12 mm,
                      40 mm deep, 6 mm chamfer) that takes the peg
container             open box at (0.15, 0.45), inner 0.18 × 0.18 m, walls 0.10 m high
cap ``c``             octagonal metal cup, 48 mm across flats, 50 mm tall, a 36 mm blind hole
                      from below (fits over the peg), ≈ 0.11 kg
peg ``p``             cylinder r = 11 mm, 100 mm tall, ≈ 0.10 kg, starts standing at (0.27, −0.25)
====================  ==========================================================================

Cap frame: origin at the centre of the octagonal prism, +z through the top plate (so "standing" is
+z up with the hole facing down), ±x and ±y normal to wall faces. Cap states (paper: standing up or
lying flat):

* ``standing``   — +z up;
* ``flat_left``  — lying on a wall face, top plate facing the robot's left (+y);
* ``flat_right`` — lying on a wall face, top plate facing the robot's right (−y).

Everything is ordinary rigid-body physics: objects have free joints and are moved only by contacts
and gravity; the robot only by joint torques (see :mod:`skillseq.sim.controller`).

Why one file of more than 400 lines: it is one scene, whose layout, objects and MjSpec builders all refer to
the same dimensions and frames; the controller, the rendering and the environment live in their own modules.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import quaternion

ASSETS = Path(__file__).parent / "assets"
PANDA_XML = ASSETS / "panda" / "panda.xml"

#: Joint names of the arm (1..7) and the two fingers.
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_left", "finger_right")
#: A comfortable start configuration: TCP above the platform, pointing down (rad).
HOME_QPOS = np.array([0.0, -0.25, 0.0, -2.25, 0.0, 2.0, np.pi / 4])
JOINT_SPEED_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
"""rad/s: the Panda's joint velocity limits, joints 1–7 (Franka Emika's datasheet)."""

PHYSICS_TIMESTEP = 0.001  # s; the controller runs every physics step (1 kHz, as on the robot)


class CapState(str, enum.Enum):
    """The cap's resting state on the platform."""

    STANDING = "standing"
    FLAT_LEFT = "flat_left"
    FLAT_RIGHT = "flat_right"


@dataclass(frozen=True)
class CellLayout:
    """Dimensions of the cell in metres (see the module docstring for the picture)."""

    platform_center: tuple[float, float] = (0.50, 0.0)
    platform_half: tuple[float, float] = (0.12, 0.16)
    platform_top: float = 0.04
    # station and container stand clear of the arm's links while caps are handled at the platform's
    # edges (at (0.45, −0.40) and (0.28, 0.42), link 6 hit the peg and link 5 the container wall)
    station_center: tuple[float, float] = (0.30, -0.42)
    station_half: float = 0.05
    station_top: float = 0.07
    hole_half: float = 0.012        # 1 mm clearance around the peg: it stands straight in it
    hole_depth: float = 0.04
    hole_chamfer: float = 0.006
    container_center: tuple[float, float] = (0.15, 0.45)
    container_inner_half: float = 0.09
    container_wall: float = 0.01
    container_height: float = 0.10
    cap_apothem: float = 0.024       # outer, centre to wall face
    cap_wall: float = 0.006
    cap_height: float = 0.05
    cap_top: float = 0.008           # thickness of the top plate
    peg_radius: float = 0.011
    peg_height: float = 0.10
    peg_start: tuple[float, float] = (0.27, -0.25)
    # initial-state ranges of the cap on the platform (uniform)
    cap_x_range: tuple[float, float] = (0.45, 0.55)
    cap_y_range: tuple[float, float] = (-0.07, 0.07)
    cap_yaw_range: tuple[float, float] = (-np.pi / 6, np.pi / 6)
    peg_xy_noise: float = 0.01       # ± m around peg_start

    @property
    def left_edge_y(self) -> float:
        return self.platform_center[1] + self.platform_half[1]

    @property
    def right_edge_y(self) -> float:
        return self.platform_center[1] - self.platform_half[1]

    @property
    def hole_bottom(self) -> float:
        return self.station_top - self.hole_depth


DEFAULT_LAYOUT = CellLayout()

#: Shapes of a :class:`CellObject`, with the number of ``size`` entries each takes (None: none).
OBJECT_SHAPES = {"box": 3, "cylinder": 2, "sphere": 1, "mjcf": None, "frame": None}
#: Names the cell itself uses (its objects, the robot and world frames).
CELL_NAMES = ("cap", "peg", "r", "g")


@dataclass(frozen=True)
class CellObject:
    """A user's object (or a bare frame) added to the cell, observed like the cap and the peg.

    Attributes:
        name: its frame name in observations (``State.objects[name]``); not ``cap``, ``peg``, ``r``, ``g``.
        pose: world pose ``[x, y, z, qw, qx, qy, qz]`` at reset (metres; scalar-first unit quaternion).
        shape: ``"box"`` (``size`` = 3 half-lengths), ``"cylinder"`` (radius, half-height; axis = local z),
            ``"sphere"`` (radius), ``"mjcf"`` (the body's contents in ``mjcf``) or ``"frame"`` (no geometry:
            a named pose, e.g. a target the skill is conditioned on).
        size: metres, as above.
        mjcf: for ``shape="mjcf"``: MJCF elements forming the body in its own frame, e.g.
            ``'<geom type="capsule" size="0.01 0.04" density="800"/><site name="tip" pos="0 0 0.05"/>'``
            (element names get the prefix ``<name>/``; no assets such as meshes).
        free: a free joint (gravity and contacts move it; the robot can push or grasp it) or fixed in the world.
        mass: kilograms (primitives only; an MJCF body's mass comes from its geoms).
        friction: sliding friction of a primitive (the cap's is 1.0).
        rgba: colour of a primitive.
    """

    name: str
    pose: tuple[float, ...]
    shape: str = "box"
    size: tuple[float, ...] = (0.02, 0.02, 0.02)
    mjcf: str = ""
    free: bool = False
    mass: float = 0.1
    friction: float = 1.0
    rgba: tuple[float, float, float, float] = (0.2, 0.45, 0.85, 1.0)

    def __post_init__(self) -> None:
        where = f"cell object {self.name!r}"
        if not isinstance(self.name, str) or not self.name or self.name in CELL_NAMES or "/" in self.name:
            raise SimError(f"{where}: the name must be a non-empty string without '/', other than "
                           f"{', '.join(CELL_NAMES)}")
        if self.shape not in OBJECT_SHAPES:
            raise SimError(f"{where}: unknown shape {self.shape!r}; known: {', '.join(OBJECT_SHAPES)}")
        try:
            pose = np.array(self.pose, dtype=float)
            size = np.array(self.size, dtype=float)
            rgba = tuple(float(v) for v in self.rgba)
            mass, friction = float(self.mass), float(self.friction)
        except (TypeError, ValueError) as exc:
            raise SimError(f"{where}: pose, size, rgba, mass and friction must be numbers ({exc})") from None
        if not isinstance(self.free, (bool, np.bool_)):
            raise SimError(f"{where}: free must be true or false, got {self.free!r}")
        if len(rgba) != 4:
            raise SimError(f"{where}: rgba takes 4 numbers, got {len(rgba)}")
        if pose.shape != (7,) or not np.all(np.isfinite(pose)):
            raise SimError(f"{where}: pose must be 7 finite numbers [x, y, z, qw, qx, qy, qz], got {pose.tolist()}")
        norm = np.linalg.norm(pose[3:])
        if abs(norm - 1.0) > 1e-3:
            raise SimError(f"{where}: the pose's quaternion {pose[3:].tolist()} has norm {norm:.4g}, not 1")
        pose[3:] /= norm
        expected = OBJECT_SHAPES[self.shape]
        if expected is not None and (size.shape != (expected,) or not np.all(size > 0) or not np.all(np.isfinite(size))):
            raise SimError(f"{where}: a {self.shape} takes {expected} positive size(s) in metres, got {size.tolist()}")
        if (self.shape == "mjcf") != bool(self.mjcf):
            raise SimError(f"{where}: give mjcf exactly when shape is 'mjcf'")
        if self.shape == "frame" and self.free:
            raise SimError(f"{where}: a frame has no body to move; it cannot be free")
        if not (np.isfinite(mass) and mass > 0 and np.isfinite(friction) and friction >= 0):
            raise SimError(f"{where}: mass must be positive and friction non-negative, got {mass}, {friction}")
        if not isinstance(self.mjcf, str):
            raise SimError(f"{where}: mjcf must be a string of MJCF elements")
        object.__setattr__(self, "pose", tuple(float(v) for v in pose))
        object.__setattr__(self, "size", tuple(float(v) for v in size) if expected is not None else ())
        object.__setattr__(self, "rgba", rgba)
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "friction", friction)
        object.__setattr__(self, "free", bool(self.free))

    @property
    def has_body(self) -> bool:
        """Whether it is a body (with geometry) rather than a bare frame."""
        return self.shape != "frame"


@dataclass
class InitialState:
    """A sampled start of an episode.

    ``cap_pose``/``peg_pose`` are world poses ``[x, y, z, qw, qx, qy, qz]`` (7,) of the object frames;
    ``robot_qpos`` (7,) arm joint angles in rad; ``gripper_width`` the finger opening in m.
    """

    cap_state: CapState
    defective: bool
    cap_pose: np.ndarray
    peg_pose: np.ndarray
    robot_qpos: np.ndarray = field(default_factory=lambda: HOME_QPOS.copy())
    gripper_width: float = 0.08


def rotation_about(axis: str, angle: float) -> np.ndarray:
    """Unit quaternion (4,) of a rotation by ``angle`` rad about the world ``axis`` ('x', 'y' or 'z')."""
    q = np.zeros(4)
    q[0] = np.cos(angle / 2)
    q[1 + "xyz".index(axis)] = np.sin(angle / 2)
    return q


def cap_orientation(state: CapState, yaw: float) -> np.ndarray:
    """Orientation (4,) of the cap frame resting in ``state``, turned by ``yaw`` rad about world z."""
    tilt = {CapState.STANDING: 0.0, CapState.FLAT_LEFT: -np.pi / 2, CapState.FLAT_RIGHT: np.pi / 2}[state]
    return quaternion.multiply(rotation_about("z", yaw), rotation_about("x", tilt))


def cap_rest_height(layout: CellLayout, state: CapState, surface: float) -> float:
    """Height of the cap frame's origin when it rests on a surface at height ``surface`` (m)."""
    half = layout.cap_height / 2 if state == CapState.STANDING else layout.cap_apothem
    return surface + half


def sample_initial_state(rng: np.random.Generator, layout: CellLayout = DEFAULT_LAYOUT,
                         cap_state: CapState | str | None = None, defective: bool | None = None,
                         cap_xy: tuple[float, float] | None = None) -> InitialState:
    """Draw an episode start: cap state (uniform over the three unless given), defect flag (fair coin
    unless given), cap position uniform in ``layout.cap_x_range × cap_y_range`` and yaw in
    ``cap_yaw_range``; the peg stands at ``peg_start`` ± ``peg_xy_noise``; the robot at home."""
    state = CapState(cap_state) if cap_state is not None else list(CapState)[rng.integers(3)]
    flag = bool(rng.integers(2)) if defective is None else bool(defective)
    x, y = cap_xy if cap_xy is not None else (rng.uniform(*layout.cap_x_range), rng.uniform(*layout.cap_y_range))
    yaw = rng.uniform(*layout.cap_yaw_range)
    cap_pose = np.concatenate([[x, y, cap_rest_height(layout, state, layout.platform_top)],
                               cap_orientation(state, yaw)])
    px, py = np.asarray(layout.peg_start) + rng.uniform(-layout.peg_xy_noise, layout.peg_xy_noise, 2)
    peg_pose = np.array([px, py, layout.peg_height / 2, 1.0, 0.0, 0.0, 0.0])
    return InitialState(state, flag, cap_pose, peg_pose)


# ----------------------------------------------------------------------------------------------
# model construction


def _box(body, name: str | None, pos, half, rgba, **kw):
    g = body.add_geom()
    if name:
        g.name = name
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.pos = list(pos)
    g.size = list(half)
    g.rgba = list(rgba)
    for key, value in kw.items():
        setattr(g, key, value)
    return g


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Quaternion of a camera at ``eye`` looking at ``target`` with world z up (camera looks along −z)."""
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return quaternion.from_matrix(np.stack([right, up, back], axis=1))


def _add_cap(spec: mujoco.MjSpec, layout: CellLayout) -> None:
    """The cap: eight wall boxes and an octagonal top plate, one rigid body."""
    body = spec.worldbody.add_body()
    body.name = "cap"
    body.add_freejoint().name = "cap"
    a, w, h, t = layout.cap_apothem, layout.cap_wall, layout.cap_height, layout.cap_top
    side = a * np.tan(np.pi / 8) + 0.0005  # half side length; a hair of overlap closes the corners
    metal = dict(density=2000.0, friction=[1.0, 0.01, 0.0001], condim=4, material="cap_metal")
    for i in range(8):
        phi = i * np.pi / 4
        g = _box(body, f"cap_wall{i}", [(a - w / 2) * np.cos(phi), (a - w / 2) * np.sin(phi), 0.0],
                 [w / 2, side, h / 2], [0.5, 0.5, 0.5, 1], **metal)
        g.quat = list(rotation_about("z", phi))
    # the octagonal top plate is the union of four face-to-face strips (each as wide as a face)
    for i in range(4):
        g = _box(body, f"cap_top{i}", [0, 0, h / 2 - t / 2], [a - 0.0002, side - 0.0005, t / 2],
                 [0.5, 0.5, 0.5, 1], **metal)
        g.quat = list(rotation_about("z", i * np.pi / 4))
    # visual-only defect mark on the top plate, tinted by Cell.reset (red when defective)
    mark = body.add_geom()
    mark.name = "cap_mark"
    mark.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    mark.size = [0.010, 0.0006, 0]
    mark.pos = [0, 0, h / 2 + 0.0006]
    mark.rgba = [0.2, 0.8, 0.2, 1]
    mark.contype = mark.conaffinity = 0
    mark.density = 0.0
    mark.group = 1


def _add_peg(spec: mujoco.MjSpec, layout: CellLayout) -> None:
    body = spec.worldbody.add_body()
    body.name = "peg"
    body.add_freejoint().name = "peg"
    g = body.add_geom()
    g.name = "peg"
    g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    g.size = [layout.peg_radius, layout.peg_height / 2, 0]
    g.density = 2700.0
    g.friction = [1.0, 0.01, 0.0001]
    g.condim = 4
    g.material = "peg_metal"


def _add_fixtures(spec: mujoco.MjSpec, layout: CellLayout) -> None:
    """Floor, platform, assembly station (with hole), container: static geoms of the world body."""
    wb = spec.worldbody
    floor = wb.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3.0, 3.0, 0.05]
    floor.material = "floor"
    px, py = layout.platform_center
    hx, hy = layout.platform_half
    top = layout.platform_top
    _box(wb, "platform", [px, py, top / 2], [hx, hy, top / 2], [0.35, 0.45, 0.6, 1])
    # a thin stripe marks the two edges used for re-orientation and side grasps (visual only)
    for name, sign in (("left", 1), ("right", -1)):
        _box(wb, f"platform_edge_{name}", [px, py + sign * (hy - 0.004), top + 0.0005], [hx, 0.004, 0.0005],
             [0.95, 0.75, 0.1, 1], contype=0, conaffinity=0, group=1)
    # assembly station: a block with a square hole made of walls around it on a base block; the
    # hole's mouth is chamfered (a 45° funnel, `chamfer` wide) so that a peg a few mm off still slides in
    sx, sy = layout.station_center
    s, hh, depth, st, c = (layout.station_half, layout.hole_half, layout.hole_depth, layout.station_top,
                           layout.hole_chamfer)
    grey = [0.55, 0.55, 0.58, 1]
    base_top = st - depth
    _box(wb, "station_base", [sx, sy, base_top / 2], [s, s, base_top / 2], grey)
    for level, inner, z0, z1 in (("low", hh, base_top, st - c), ("high", hh + c, st - c, st)):
        wall, zc, zh = (s - inner) / 2, (z0 + z1) / 2, (z1 - z0) / 2
        _box(wb, f"station_{level}_px", [sx + inner + wall, sy, zc], [wall, s, zh], grey)
        _box(wb, f"station_{level}_nx", [sx - inner - wall, sy, zc], [wall, s, zh], grey)
        _box(wb, f"station_{level}_py", [sx, sy + inner + wall, zc], [inner, wall, zh], grey)
        _box(wb, f"station_{level}_ny", [sx, sy - inner - wall, zc], [inner, wall, zh], grey)
    plate = 0.0015  # half-thickness of the chamfer plates; their inner face is the 45° slope
    r = hh + c / 2 + plate / np.sqrt(2)
    for name, angle in (("px", 0.0), ("py", np.pi / 2), ("nx", np.pi), ("ny", -np.pi / 2)):
        g = _box(wb, f"station_chamfer_{name}", [sx + r * np.cos(angle), sy + r * np.sin(angle), st - c / 2],
                 [plate, hh + c, c / np.sqrt(2)], grey)
        # tilt the plate by 45° about its long (tangential) axis, leaning outwards, then turn it to its side
        g.quat = list(quaternion.multiply(rotation_about("z", angle), rotation_about("y", -np.pi / 4)))
    # container: floor and four walls
    cx, cy = layout.container_center
    ci, cw, ch = layout.container_inner_half, layout.container_wall, layout.container_height
    tan = [0.7, 0.55, 0.35, 1]
    _box(wb, "container_floor", [cx, cy, cw / 2], [ci + cw, ci + cw, cw / 2], tan)
    for name, dx, dy, half in (("px", ci + cw / 2, 0, [cw / 2, ci + cw, ch / 2]),
                               ("nx", -ci - cw / 2, 0, [cw / 2, ci + cw, ch / 2]),
                               ("py", 0, ci + cw / 2, [ci, cw / 2, ch / 2]),
                               ("ny", 0, -ci - cw / 2, [ci, cw / 2, ch / 2])):
        _box(wb, f"container_{name}", [cx + dx, cy + dy, ch / 2], half, tan)


def _add_texture(spec: mujoco.MjSpec, name: str, kind: int, builtin: int, rgb1: list[float], rgb2: list[float],
                 size: int) -> None:
    texture = spec.add_texture()
    texture.name, texture.type, texture.builtin = name, kind, builtin
    texture.rgb1, texture.rgb2 = rgb1, rgb2
    texture.width = texture.height = size


def _add_visuals(spec: mujoco.MjSpec) -> None:
    _add_texture(spec, "floor", mujoco.mjtTexture.mjTEXTURE_2D, mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                 [0.62, 0.62, 0.60], [0.55, 0.55, 0.53], 512)
    _add_texture(spec, "sky", mujoco.mjtTexture.mjTEXTURE_SKYBOX, mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                 [0.85, 0.88, 0.92], [0.45, 0.5, 0.58], 256)
    mat = spec.add_material()
    mat.name = "floor"
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor"
    mat.texrepeat = [16, 16]
    mat.reflectance = 0.0
    for name, rgba, spec_ in (("cap_metal", [0.78, 0.74, 0.62, 1], 0.8), ("peg_metal", [0.45, 0.5, 0.58, 1], 0.8)):
        m = spec.add_material()
        m.name = name
        m.rgba = rgba
        m.specular = spec_
        m.shininess = 0.6
    light = spec.worldbody.add_light()
    light.name = "sun"
    light.pos = [0.6, -0.3, 2.5]
    light.dir = [-0.1, 0.1, -1.0]
    light.diffuse = [0.55, 0.55, 0.55]
    light.castshadow = True
    fill = spec.worldbody.add_light()
    fill.name = "fill"
    fill.pos = [1.5, 1.0, 1.5]
    fill.dir = [-1.0, -0.6, -0.8]
    fill.diffuse = [0.25, 0.25, 0.25]
    fill.castshadow = False
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.15, 0.15, 0.15]
    spec.visual.quality.shadowsize = 4096
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    cam = spec.worldbody.add_camera()
    cam.name = "cell"
    eye, target = np.array([1.42, -0.58, 1.02]), np.array([0.33, 0.02, 0.24])
    cam.pos = list(eye)
    cam.quat = list(_look_at(eye, target))
    cam.fovy = 45.0
    top = spec.worldbody.add_camera()
    top.name = "top"
    eye, target = np.array([0.42, 0.0, 1.55]), np.array([0.42, 0.0, 0.0])
    top.pos = list(eye)
    top.quat = list(quaternion.multiply(rotation_about("z", -np.pi / 2), [1.0, 0.0, 0.0, 0.0]))
    top.fovy = 45.0


def _add_object(spec: mujoco.MjSpec, item: CellObject) -> None:
    """A user's object: a body ``item.name`` (free joint of the same name when ``item.free``) at its pose, or a
    site ``item.name`` on the world body for a frame."""
    position, orientation = list(item.pose[:3]), list(item.pose[3:])
    if item.shape == "frame":
        site = spec.worldbody.add_site()
        site.name, site.pos, site.quat = item.name, position, orientation
        site.size = [0.01, 0.01, 0.01]
        site.rgba = [0.9, 0.3, 0.1, 0.6]
        site.group = 1
        return
    if item.shape == "mjcf":
        joint = '<freejoint name="joint"/>' if item.free else ""
        xml = f'<mujoco><worldbody><body name="body">{joint}{item.mjcf}</body></worldbody></mujoco>'
        try:
            child = mujoco.MjSpec.from_string(xml)
        except ValueError as exc:
            raise SimError(f"cell object {item.name!r}: invalid MJCF ({exc})") from None
        frame = spec.worldbody.add_frame()
        frame.pos, frame.quat = position, orientation
        spec.attach(child, prefix=f"{item.name}/", frame=frame)
        spec.body(f"{item.name}/body").name = item.name
        if item.free:
            spec.joint(f"{item.name}/joint").name = item.name
        return
    body = spec.worldbody.add_body()
    body.name, body.pos, body.quat = item.name, position, orientation
    if item.free:
        body.add_freejoint().name = item.name
    geom = body.add_geom()
    geom.name = item.name
    geom.type = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
                 "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}[item.shape]
    geom.size = list(item.size) + [0.0] * (3 - len(item.size))
    geom.mass = item.mass
    geom.friction = [item.friction, 0.01, 0.0001]
    geom.condim = 4
    geom.rgba = list(item.rgba)


def build_spec(layout: CellLayout = DEFAULT_LAYOUT, objects: tuple[CellObject, ...] = ()) -> mujoco.MjSpec:
    """The cell as an editable :class:`mujoco.MjSpec` (Panda from the vendored MJCF plus the cell), with the
    user's ``objects`` added."""
    spec = mujoco.MjSpec.from_file(str(PANDA_XML))
    spec.modelname = "skillseq_cell"
    opt = spec.option
    opt.timestep = PHYSICS_TIMESTEP
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # elliptic friction cones with a high impratio make friction grasps stiff against slip
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.iterations = 50
    opt.ls_iterations = 20
    # (MuJoCo 4 generates several contact points between flat convex faces by default: multi-CCD)
    _add_visuals(spec)
    _add_fixtures(spec, layout)
    _add_cap(spec, layout)
    _add_peg(spec, layout)
    names = [item.name for item in objects]
    if len(set(names)) != len(names):
        raise SimError(f"cell objects: a name appears twice in {names}")
    for item in objects:
        _add_object(spec, item)
    return spec


@functools.lru_cache(maxsize=4)
def build_model(layout: CellLayout = DEFAULT_LAYOUT, objects: tuple[CellObject, ...] = ()) -> mujoco.MjModel:
    """Compiled model of the cell (cached per layout and objects; treat it as read-only except ``geom_rgba``)."""
    spec = build_spec(layout, tuple(objects))
    try:
        return spec.compile()
    except ValueError as exc:
        raise SimError(f"the cell with objects {[item.name for item in objects]} does not compile: {exc}") from None
