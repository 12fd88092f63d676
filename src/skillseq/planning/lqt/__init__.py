"""Riemannian linear quadratic tracking on R³ × S³ × R¹ (the paper's §V-A.2; docs/theory.md, "Riemannian LQT").

    result = lqt.track(means, covariances, start, dt=0.02, options=lqt.TrackingOptions())

:func:`track` (:mod:`.tracker`) iterates Riccati passes (:mod:`.riccati`) along a nominal trajectory, each
rolled out on the manifold (:mod:`.rollout`) on the inputs :mod:`.problem` validates; :func:`track_batch`
(:mod:`.batch`) is the least-squares solution in one tangent space, a test oracle.
"""

from skillseq.planning.lqt.batch import BatchLQTResult, track_batch
from skillseq.planning.lqt.options import (COST_RTOL, DEFAULT_CONTROL_WEIGHT, DEFAULT_DT, DEFAULT_MAX_PASSES,
                                           DEFAULT_TERMINAL_VELOCITY_WEIGHT, DEFAULT_TOL, DIM, STATE_DIM, STEP_SIZES,
                                           TrackingOptions)
from skillseq.planning.lqt.tracker import LQTResult, track

__all__ = ["BatchLQTResult", "COST_RTOL", "DEFAULT_CONTROL_WEIGHT", "DEFAULT_DT", "DEFAULT_MAX_PASSES",
           "DEFAULT_TERMINAL_VELOCITY_WEIGHT", "DEFAULT_TOL", "DIM", "LQTResult", "STATE_DIM", "STEP_SIZES",
           "TrackingOptions", "track", "track_batch"]
