"""The LQT's dimensions, defaults and :class:`TrackingOptions` (docs/theory.md, "Riemannian LQT").

Units: positions and the gripper in metres, orientations in S³-radians (half the rotation angle), time in
seconds. Velocities are in m/s and S³-rad/s, controls (accelerations) in m/s² and S³-rad/s², all in
left-trivialized (body) tangent coordinates of the current point.
"""

from __future__ import annotations

from dataclasses import dataclass


from skillseq import validation
from skillseq.errors import InvalidInput

DIM = 7
"""Tangent dimension of R³ × S³ × R¹."""

STATE_DIM = 2 * DIM
"""Size of the tangent-space LQ state ``[position error; velocity]``."""

AUGMENTED_DIM = STATE_DIM + 1
"""The LQ state augmented with a constant 1, which carries the affine terms."""

DEFAULT_DT = 0.02
"""Sampling period in seconds (50 Hz, paper §VI-A)."""

DEFAULT_CONTROL_WEIGHT = 1.0
"""Default ``r`` of ``R = r I₇`` (per step, in (m/s²)⁻² and (S³-rad/s²)⁻²): a closed loop of about
``(λ/r)^{1/4}`` rad/s for a tracking precision λ (docs/theory.md, "Choosing r"; measured in docs/decisions.md)."""

DEFAULT_TERMINAL_VELOCITY_WEIGHT = 0.0
"""Default ``q_v`` of ``Q_{v,T} = q_v I₇`` (in (m/s)⁻², (S³-rad/s)⁻²): the final velocity is free, as in the
paper, which omits the velocity from the cost; ``q_v = 1e4`` makes a final 1 cm/s cost as much as a 1-std
tracking error at 1 cm std."""

DEFAULT_MAX_PASSES = 15
"""At most this many Riccati passes."""

DEFAULT_TOL = 1e-4
"""Convergence threshold on the nominal change ``max_t ‖Log_{x̄_t}(x_t)‖`` between passes (metres and
S³-rad mixed); why not smaller: docs/decisions.md."""

COST_RTOL = 1e-12
"""A pass is rejected when it raises J above ``(1 + COST_RTOL)`` times the lowest J seen so far: J never
increases beyond its floating-point rounding, which this bounds (evaluations of J in other summation
orders and in extended precision differ by < 1e-14 relative; docs/decisions.md)."""

STEP_SIZES = (1.0, 0.5, 0.25, 0.125, 0.0625)
"""Backtracking of a pass whose full step raises J: its feed-forward is scaled by these factors in turn
(:func:`skillseq.planning.lqt.riccati.damped`); the first that does not raise J is accepted, and only a
full step can signal convergence."""

FIRST_NOMINALS = ("auto", "best", "start", "means")
"""The nominal of the first Riccati pass (without a warm start): ``"start"``: ``x̄_t = x_1`` (the ordinary LQT in
``T_{x_1}``); ``"means"``: ``x̄_t = μ̂_t``; ``"best"``: both, keeping the lower J; ``"auto"`` (default): ``"best"``
with velocity targets, ``"start"`` without (the behaviour the e-bike results were measured with). Why and
what it changes: docs/theory.md §12.1 and docs/reproduction.md."""

B_MODES = ("paper", "exact")
"""``"paper"``: ``B = [0; Δt I]`` as printed; ``"exact"``: ``B = [½Δt² I; Δt I]``."""


@dataclass(frozen=True)
class TrackingOptions:
    """How :func:`skillseq.planning.lqt.track` weighs tracking against effort, and how long it iterates.

    Attributes:
        control_weight: ``r > 0`` of ``R = r I₇`` (default 1.0, see :data:`DEFAULT_CONTROL_WEIGHT`).
        terminal_velocity_weight: ``q_v ≥ 0`` of ``Q_{v,T} = q_v I₇`` (default 0: free final velocity).
        b_mode: ``"paper"`` (``B = [0; Δt I]``, as printed) or ``"exact"`` (``B = [½Δt² I; Δt I]``).
        max_passes: at most this many Riccati passes (≥ 1).
        tol: convergence threshold on the nominal change (see :data:`DEFAULT_TOL`).
        first_nominal: ``"auto"`` (default), ``"best"``, ``"start"`` or ``"means"`` (see :data:`FIRST_NOMINALS`).
    """

    control_weight: float = DEFAULT_CONTROL_WEIGHT
    terminal_velocity_weight: float = DEFAULT_TERMINAL_VELOCITY_WEIGHT
    b_mode: str = "paper"
    max_passes: int = DEFAULT_MAX_PASSES
    tol: float = DEFAULT_TOL
    first_nominal: str = "auto"

    def __post_init__(self) -> None:
        object.__setattr__(self, "control_weight", validation.positive_number(self.control_weight, "control_weight"))
        object.__setattr__(self, "terminal_velocity_weight",
                           validation.positive_number(self.terminal_velocity_weight, "terminal_velocity_weight", allow_zero=True))
        if self.b_mode not in B_MODES:
            raise InvalidInput(f"b_mode: expected one of {B_MODES}, got {self.b_mode!r}")
        object.__setattr__(self, "max_passes", validation.positive_integer(self.max_passes, "max_passes"))
        object.__setattr__(self, "tol", validation.positive_number(self.tol, "tol"))
        if not isinstance(self.first_nominal, str) or self.first_nominal not in FIRST_NOMINALS:
            raise InvalidInput(f"first_nominal: expected one of {FIRST_NOMINALS}, got {self.first_nominal!r}")
