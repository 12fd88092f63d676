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

from skillseq import archive, validation
from skillseq.errors import InvalidDemonstration, InvalidModelFile
from skillseq.state import RESERVED_FRAMES, State, entity_pose

FILE_KIND = "demonstrations"
FILE_VERSION = 1
FILE_SUFFIX = ".demos"


@dataclass(frozen=True)
class Demonstration:
    """One kinesthetic (or scripted) demonstration.

    Attributes:
        robot: ``(T, 8)`` end-effector states in the world frame.
        objects: ``{name: (T, 7)}`` world poses of the objects over time.
        dt: sampling period in seconds (the paper records at 50 Hz, dt = 0.02).
        label: optional name of the skill instance (e.g. ``"top"``), used for plots and reports only.
    """

    robot: np.ndarray
    objects: Mapping[str, np.ndarray] = field(default_factory=dict)
    dt: float = 0.02
    label: str | None = None

    def __post_init__(self) -> None:
        robot = validation.robot_states(self.robot, "demonstration.robot", ndim=2, error=InvalidDemonstration)
        if len(robot) < 2:
            raise InvalidDemonstration(f"demonstration.robot: needs at least 2 samples, got {len(robot)}")
        checked = {}
        for name, poses in dict(self.objects).items():
            if name in RESERVED_FRAMES:
                raise InvalidDemonstration(f"demonstration.objects: '{name}' is reserved for the robot/global frame")
            where = f"demonstration.objects['{name}']"
            poses = np.asarray(poses, dtype=float)
            if poses.ndim == 1:
                poses = np.broadcast_to(poses, (len(robot), poses.shape[0]))
            poses = validation.object_poses(poses, where, ndim=2, error=InvalidDemonstration)
            if len(poses) != len(robot):
                raise InvalidDemonstration(f"{where}: has {len(poses)} samples but robot has {len(robot)}")
            checked[name] = poses
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise InvalidDemonstration(f"demonstration.dt: must be a positive number of seconds, got {self.dt}")
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "objects", checked)
        object.__setattr__(self, "dt", float(self.dt))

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
    demonstrations = []
    for i, record in enumerate(records):
        try:
            robot = arrays[f"demo{i}/robot"]
            objects = {name: arrays[f"demo{i}/object/{name}"] for name in record["objects"]}
            dt, label = record["dt"], record.get("label")
        except (KeyError, TypeError) as exc:
            raise InvalidModelFile(f"{path}: demonstration {i} is incomplete (missing {exc})") from None
        try:
            demonstrations.append(Demonstration(robot=robot, objects=objects, dt=dt, label=label))
        except InvalidDemonstration as exc:
            raise InvalidDemonstration(f"{path}: demonstration {i}: {exc}") from None
    return demonstrations
