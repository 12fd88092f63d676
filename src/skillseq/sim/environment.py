"""The simulated cell as an ``Environment`` for the execution loop (paper Alg. 2).

``observe() -> skillseq.State`` returns the exact robot state (proprioception) and noisy object
poses (:mod:`skillseq.sim.perception`); ``track(reference) -> TrackResult`` makes the impedance
controller follow a reference of robot states ``(T, 8)`` sampled every 0.02 s (gripper column =
desired finger opening in m) on the physics. Nothing else moves the robot or the objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.sim.cell import Cell
from skillseq.sim.controller import REFERENCE_DT, ImpedanceController, ImpedanceGains, StepHook, track
from skillseq.sim.perception import ORIENTATION_NOISE, POSITION_NOISE, Inspection, Perception
from skillseq.sim.predicates import Verdict, task_succeeded
from skillseq.sim.scene import DEFAULT_LAYOUT, CapState, CellLayout, InitialState, sample_initial_state

#: Largest distance (m) between the current TCP and a reference's first pose that track() accepts.
MAX_START_JUMP = 0.05


@dataclass
class TrackResult:
    """Outcome of tracking one reference.

    ``robot`` (T, 8) the measured robot state at each reference instant (the first is the state
    before moving), ``objects`` {name: (T, 7)} true object poses at the same instants, ``errors`` (T,)
    TCP position error ‖p_ref − p‖ in m, ``state`` the observation (noisy) after the motion.
    """

    robot: np.ndarray
    objects: dict[str, np.ndarray]
    errors: np.ndarray
    state: object
    dt: float = REFERENCE_DT

    @property
    def max_error(self) -> float:
        return float(self.errors.max()) if len(self.errors) else 0.0


class SimEnvironment:
    """The cell behind the ``observe``/``track`` protocol.

    Args:
        seed: seeds the initial state (when ``initial`` is None) and the perception noise.
        cap_state, defective: fix the sampled cap's state / defect flag (random when None).
        initial: an explicit :class:`InitialState` instead of a sampled one.
        position_noise, orientation_noise: RMS perception errors in m and rad (0 for ground truth).
        gains: impedance gains of the controller.
        hook: called with the cell after every physics step (e.g. ``VideoRecorder.callback``).
    """

    def __init__(self, seed: int = 0, cap_state: CapState | str | None = None, defective: bool | None = None,
                 initial: InitialState | None = None, layout: CellLayout = DEFAULT_LAYOUT,
                 position_noise: float = POSITION_NOISE, orientation_noise: float = ORIENTATION_NOISE,
                 gains: ImpedanceGains | None = None, hook: StepHook | None = None):
        self.cell = Cell(layout)
        self.controller = ImpedanceController(self.cell, gains)
        self.hook = hook
        rng = np.random.default_rng(seed)
        self.perception = Perception(self.cell, rng, position_noise, orientation_noise)
        self.cell.reset(initial if initial is not None else
                        sample_initial_state(rng, layout, cap_state=cap_state, defective=defective))

    @classmethod
    def wrap(cls, cell: Cell, controller: ImpedanceController | None = None, seed: int = 0,
             position_noise: float = POSITION_NOISE, orientation_noise: float = ORIENTATION_NOISE,
             hook: StepHook | None = None) -> SimEnvironment:
        """An environment around an existing, already reset ``cell`` (e.g. one a scripted
        demonstrator has brought into a skill's precondition), without resetting it."""
        env = cls.__new__(cls)
        env.cell = cell
        env.controller = controller or ImpedanceController(cell)
        env.hook = hook
        env.perception = Perception(cell, np.random.default_rng(seed), position_noise, orientation_noise)
        return env

    def observe(self):
        """Current ``skillseq.State``: exact robot state (8,), noisy cap and peg poses (7,)."""
        from skillseq.state import State

        return State(robot=self.cell.robot_state(), objects=self.perception.object_poses())

    def inspect(self) -> Inspection:
        """The cap's state and defect flag, as the inspection station reports them."""
        return self.perception.inspect_cap()

    def track(self, reference: np.ndarray, dt: float = REFERENCE_DT) -> TrackResult:
        """Follow ``reference`` (T, 8) sampled every ``dt`` s with the impedance controller.

        Raises ``ValueError`` for a malformed reference or one that starts more than
        :data:`MAX_START_JUMP` from the current TCP (a planner bug, not something to lunge at)."""
        reference = np.asarray(reference, dtype=float)
        if reference.ndim != 2 or reference.shape[1] != 8 or len(reference) < 1:
            raise ValueError(f"reference must have shape (T, 8), got {reference.shape}")
        if not np.all(np.isfinite(reference)):
            raise ValueError("reference holds non-finite values")
        jump = float(np.linalg.norm(reference[0, :3] - self.cell.tcp_pose()[:3]))
        if jump > MAX_START_JUMP:
            raise ValueError(f"reference starts {jump * 100:.1f} cm from the TCP (limit {MAX_START_JUMP * 100:.0f} cm)")
        log = track(self.cell, self.controller, reference, dt, hook=self.hook)
        return TrackResult(log.robot, log.objects, log.errors, self.observe(), dt)

    def success(self, task: str) -> Verdict:
        """Task-1 ('task1') or Task-2 ('task2') success on the physical state."""
        return task_succeeded(self.cell, task)
