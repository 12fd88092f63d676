"""A plan's reference trajectory, for a controller outside skillseq: computed once from the planning state
and written as CSV or NPZ.

    plan = task.plan(state, goal=goal)
    reference = plan_reference(task, plan)          # the LQT through the plan's Gaussians (no re-observation)
    write_reference("reference.csv", reference, plan)

This is the open-loop reference: the composed model's Gaussians along s* at the planning state, tracked by
the Riemannian LQT from the observed robot state (paper §V-A.2). :func:`skillseq.execute` re-observes before
every skill instead (Alg. 2); use it wherever the robot can be driven from Python.

Columns (both formats): ``t`` (s), ``x, y, z`` (m), ``qw, qx, qy, qz`` (scalar-first unit quaternion),
``gripper`` (m), ``skill`` (index in the task), ``component`` (of the composed model). The NPZ holds the
arrays ``t (T,)``, ``states (T, 8)``, ``velocities (T, 7)``, ``skill (T,)``, ``component (T,)`` and ``dt ()``.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from skillseq import archive
from skillseq.errors import InvalidInput
from skillseq.execution import Reference
from skillseq.planning import lqt
from skillseq.planning.lqt import TrackingOptions
from skillseq.task import Plan, Task

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "gripper", "skill", "component")
FORMATS = (".csv", ".npz")


def plan_reference(task: Task, plan: Plan, tracking: TrackingOptions = TrackingOptions()) -> Reference:
    """The LQT reference ``(T, 8)`` through ``plan``'s Gaussians from the robot state it was planned from."""
    solution = lqt.track(start=plan.state.robot, dt=task.dt, options=tracking, **plan.tracking_targets)
    return Reference(states=solution.states, velocities=solution.velocities, dt=task.dt, skill="·".join(task.names),
                     position=0)


def skill_indices(plan: Plan) -> np.ndarray:
    """``(T,)`` the task position of the skill every step of ``plan`` belongs to."""
    indices = np.zeros(plan.horizon, dtype=np.int64)
    for segment in plan.segments:
        indices[segment.start:segment.stop] = segment.position
    return indices


def write_reference(path: str | os.PathLike[str], reference: Reference, plan: Plan) -> Path:
    """Write ``reference`` with the skill and component of every step to ``path`` (``.csv`` or ``.npz``,
    chosen by the suffix), atomically. Returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise InvalidInput(f"{path}: the reference is written as .csv or .npz, not {path.suffix or 'no suffix'!r}")
    states = np.asarray(reference.states, dtype=float)
    if len(states) != plan.horizon:
        raise InvalidInput(f"reference: {len(states)} states for a plan of {plan.horizon} steps")
    time = np.arange(len(states)) * reference.dt
    skills, components = skill_indices(plan), np.asarray(plan.path, dtype=np.int64)
    if suffix == ".csv":
        lines = [",".join(COLUMNS)]
        lines += [",".join([f"{t:.6f}", *(f"{v:.9g}" for v in state), str(s), str(k)])
                  for t, state, s, k in zip(time, states, skills, components)]
        data = ("\n".join(lines) + "\n").encode("utf-8")
    else:
        buffer = io.BytesIO()
        np.savez(buffer, t=time, states=states, velocities=np.asarray(reference.velocities, dtype=float),
                 skill=skills, component=components, dt=np.array(reference.dt))
        data = buffer.getvalue()
    archive.write_atomically(path, lambda stream: stream.write(data))
    return path

