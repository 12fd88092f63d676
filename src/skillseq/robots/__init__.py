"""Real robots behind :class:`skillseq.execution.Environment`, and kinesthetic recording.

* :mod:`skillseq.robots.recording` — :func:`record_demonstration`: sample a robot guided by hand into a
  :class:`skillseq.Demonstration` (any robot with ``observe``, ``clock`` and ``guiding``).
* :mod:`skillseq.robots.franky` — :class:`FrankyEnvironment`: a Franka Panda/FR3 over franky-control
  (the ``franka`` extra; imported only when used).

This package sits beside :mod:`skillseq.sim`: it uses the library's lower layers and nothing above them.
"""

from skillseq.robots.recording import Recordable, record_demonstration

__all__ = ["Recordable", "record_demonstration"]
