"""Demonstrations: robot trajectories with the object poses they were recorded with.

A demonstration holds the end-effector states ``robot (T, 8)`` = ``[x, y, z, qw, qx, qy, qz, gripper]``
sampled every ``dt`` seconds and, for every object, its world pose over time ``(T, 7)`` (a single
``(7,)`` pose is taken as constant). Skill models use the object poses at the first sample as frames
(docs/theory.md §6.2) and the poses at the last sample for the condition models (§7).

File format (docs/file-formats.md): a skillseq archive of kind ``"demonstrations"`` holding all
demonstrations of one set; :func:`load_demonstrations` also accepts a directory of such files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skillseq import archive, plausibility, validation
from skillseq.errors import InvalidDemonstration, InvalidModelFile
from skillseq.state import RESERVED_FRAMES, State, entity_pose

FILE_KIND = "demonstrations"
FILE_VERSION = 1
FILE_SUFFIX = ".demos"

DEFAULT_DT = 0.02
"""Sampling period (s) assumed, with a warning, when a :class:`Demonstration` is built without ``dt``."""


@dataclass(frozen=True)
class Demonstration:
    """One kinesthetic (or scripted) demonstration.

    Attributes:
        robot: ``(T, 8)`` end-effector states in the world frame.
        objects: ``{name: (T, 7)}`` world poses of the objects over time.
        dt: sampling period in seconds. Give it: when omitted, :data:`DEFAULT_DT` (0.02 s, the paper's 50 Hz)
            is used with a :class:`~skillseq.errors.SkillseqWarning`, since a wrong ``dt`` silently rescales
            every duration and speed (20 s recorded at 10 Hz would become 4 s).
        label: optional name of the skill instance (e.g. ``"top"``), used for plots and reports only.
    """

    robot: np.ndarray
    objects: Mapping[str, np.ndarray] = field(default_factory=dict)
    dt: float | None = None
    label: str | None = None

    def __post_init__(self) -> None:
        robot = validation.robot_states(self.robot, "demonstration.robot", ndim=2, error=InvalidDemonstration)
        if len(robot) < 2:
            raise InvalidDemonstration(f"demonstration.robot: needs at least 2 samples, got {len(robot)}")
        checked = {}
        objects = validation.mapping(self.objects, "demonstration.objects", InvalidDemonstration)
        for name, poses in objects.items():
            validation.text(name, "demonstration.objects: object name", InvalidDemonstration, empty=False)
            if name in RESERVED_FRAMES:
                raise InvalidDemonstration(f"demonstration.objects: '{name}' is reserved for the robot/global frame")
            where = f"demonstration.objects['{name}']"
            poses = validation.as_array(poses, where, (7,), error=InvalidDemonstration)
            if poses.ndim == 1:
                poses = np.broadcast_to(poses, (len(robot), poses.shape[0]))
            poses = validation.object_poses(poses, where, ndim=2, error=InvalidDemonstration)
            if len(poses) != len(robot):
                raise InvalidDemonstration(f"{where}: has {len(poses)} samples but robot has {len(robot)}")
            checked[name] = poses
        dt = self.dt
        if dt is None:
            dt = DEFAULT_DT
            plausibility.warn(f"demonstration.dt: not given; assuming {DEFAULT_DT} s (50 Hz). Pass the "
                              "recording's sampling period, e.g. Demonstration(robot, objects, dt=0.1)", stacklevel=2)
        dt = validation.period(dt, "demonstration.dt", InvalidDemonstration)
        if self.label is not None:
            validation.text(self.label, "demonstration.label", InvalidDemonstration)
        where = f"demonstration{'' if self.label is None else ' ' + repr(self.label)}"
        plausibility.check_gripper(robot[:, 7], f"{where}: robot", stacklevel=3)
        # the hand only: an object turned half a turn about z is as likely as any other, a tool pointing up is not
        plausibility.check_quaternion_order(robot[:, 3:7], f"{where}: robot", stacklevel=3)
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "objects", checked)
        object.__setattr__(self, "dt", dt)

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return len(self.robot)

    @property
    def duration(self) -> float:
        """Length in seconds, ``(T − 1) · dt``."""
        return (self.n_samples - 1) * self.dt

    def state_at(self, index: int) -> State:
        """The system state at sample ``index`` (0 = start, −1 = end)."""
        return State(robot=self.robot[index], objects={name: poses[index] for name, poses in self.objects.items()})

    def frame_pose(self, name: str, index: int = 0) -> np.ndarray:
        """World pose ``(7,)`` of frame ``name`` (object, ``"r"``, ``"g"``) at sample ``index``."""
        return entity_pose(name, self.robot[index], {k: v[index] for k, v in self.objects.items()},
                           where="demonstration")


def save_demonstrations(path: str | Path, demonstrations: Sequence[Demonstration]) -> Path:
    """Write demonstrations to one archive file (atomic; no pickle). Returns the path written.

    Layout: header ``{"demonstrations": [{"n_samples", "dt", "label", "objects": [names]}, ...]}``,
    arrays ``demo{i}/robot (T, 8)`` and ``demo{i}/object/{name} (T, 7)``.
    """
    if not demonstrations:
        raise InvalidDemonstration("save_demonstrations: nothing to save (empty list)")
    records, arrays = [], {}
    for i, demo in enumerate(demonstrations):
        records.append({"n_samples": demo.n_samples, "dt": demo.dt, "label": demo.label,
                        "objects": sorted(demo.objects)})
        arrays[f"demo{i}/robot"] = demo.robot
        for name, poses in demo.objects.items():
            arrays[f"demo{i}/object/{name}"] = poses
    path = Path(path)
    archive.write_archive(path, FILE_KIND, FILE_VERSION, {"demonstrations": records}, arrays)
    return path


def load_demonstrations(path: str | Path) -> list[Demonstration]:
    """Read demonstrations from an archive file, or from every ``*.demos`` file of a directory (sorted by name).

    Raises :class:`InvalidModelFile` naming the file for corrupt or foreign files, and
    :class:`InvalidDemonstration` for well-formed files with invalid content.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob(f"*{FILE_SUFFIX}"))
        if not files:
            raise InvalidModelFile(f"{path}: directory holds no demonstration files (*{FILE_SUFFIX})")
        return [demo for file in files for demo in load_demonstrations(file)]
    header, arrays = archive.read_archive(path, FILE_KIND, FILE_VERSION)
    records = header.get("demonstrations")
    if not isinstance(records, list) or not records:
        raise InvalidModelFile(f"{path}: header field 'demonstrations' must be a non-empty list")
    demonstrations, used = [], {}
    for i, record in enumerate(records):
        where = f"{path}: demonstration {i}"
        try:
            record = validation.mapping(record, where, InvalidModelFile)
            missing = [name for name in ("n_samples", "dt", "objects") if name not in record]
            missing += [f"demo{i}/robot"] if f"demo{i}/robot" not in arrays else []
            if missing:
                raise InvalidModelFile(f"{where} is incomplete (missing {missing})")
            names = validation.names(record["objects"], f"{where}: objects", InvalidModelFile)
            n_samples = validation.integer(record["n_samples"], f"{where}: n_samples", 2, error=InvalidModelFile)
            label = record.get("label")
            if label is not None:
                validation.text(label, f"{where}: label", InvalidModelFile)
            keys = [f"demo{i}/robot"] + [f"demo{i}/object/{name}" for name in names]
            absent = [key for key in keys if key not in arrays]
            if absent:
                raise InvalidModelFile(f"{where} is incomplete (missing the arrays {absent})")
            robot = validation.real_array(arrays[keys[0]], f"{where}: robot", (n_samples, 8), InvalidModelFile)
            objects = {name: validation.real_array(arrays[key], f"{where}: object '{name}'", (n_samples, 7),
                                                   InvalidModelFile)
                       for name, key in zip(names, keys[1:])}
            used.update(dict.fromkeys(keys))
            demonstrations.append(Demonstration(robot=robot, objects=objects, dt=record["dt"], label=label))
        except InvalidDemonstration as exc:
            raise InvalidDemonstration(f"{where}: {exc}") from None
    archive.check_all_used(arrays, used, f"{path}", f" (the header lists {len(records)} demonstrations)")
    return demonstrations
