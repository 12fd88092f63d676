"""Exception types of skillseq.

Every exception raised on bad input derives from :class:`SkillseqError` and its message names the
offending input (file, field, shape or value), so that a user never has to read a traceback from
deep inside numpy.
"""

from __future__ import annotations


class SkillseqError(Exception):
    """Base class of every error skillseq raises on purpose."""


class InvalidInput(SkillseqError, ValueError):
    """An array argument has the wrong shape, non-finite values or an invalid quaternion."""


class InvalidDemonstration(InvalidInput):
    """A demonstration (or a set of them) cannot be used for learning."""


class InvalidModelFile(SkillseqError, ValueError):
    """A skill, task or demonstration file is corrupt, truncated, foreign or of a newer version."""


class UnknownFrame(SkillseqError, KeyError):
    """A frame (entity) name is not known to the model or missing from the observed state."""

    def __str__(self) -> str:  # KeyError would otherwise print the message in quotes
        return str(self.args[0]) if self.args else ""


class NotEnoughData(InvalidDemonstration):
    """Fewer samples or demonstrations than the model needs (e.g. than the number of components)."""


class InfeasibleHorizon(SkillseqError, ValueError):
    """No state sequence of the requested length exists (durations, transitions or final states)."""


class NumericalError(SkillseqError, ArithmeticError):
    """A covariance stayed singular after regularization, or an iteration diverged."""


class SimError(SkillseqError, ValueError, RuntimeError):
    """The simulated cell (:mod:`skillseq.sim`) cannot do what was asked: an unknown skill, instance, task,
    sequence or object, a malformed reference or one that starts far from the robot, a cell that was not
    reset, scripted demonstrations that keep failing, no rendering. It is a ValueError and a RuntimeError too,
    so that callers written against the cell's earlier bare exceptions keep working."""


class RenderingUnavailable(SimError):
    """No offscreen OpenGL context could be created for rendering (EGL, OSMesa or a display)."""


class RobotError(SkillseqError, RuntimeError):
    """A robot refused or aborted a command (or the connection failed); the message carries the robot's own."""


class MotionError(RobotError):
    """The arm's motion was rejected or aborted (e.g. a libfranka ``ControlException`` after a reflex)."""


class GripperError(RobotError):
    """A gripper command failed (e.g. a libfranka ``CommandException`` of the gripper)."""


class SkillseqWarning(UserWarning):
    """A likely mistake that skillseq accepts but reports through :mod:`warnings`: implausible units (a
    gripper opening above 0.2 m, a reproduction faster than the Panda can move), the default sampling period
    used without being given, quaternions that look like ``(x, y, z, w)``, more components than the data
    supports, a command the simulated cell clamps. Silence one with
    ``warnings.filterwarnings("ignore", category=skillseq.errors.SkillseqWarning)``, or turn them into errors
    with ``"error"``."""
