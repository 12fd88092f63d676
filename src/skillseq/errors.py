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


class SimError(SkillseqError, RuntimeError):
    """The simulated cell cannot do what was asked (a missing extra, an unknown object, no rendering)."""


class RenderingUnavailable(SimError):
    """No offscreen OpenGL context could be created for rendering (EGL, OSMesa or a display)."""
