"""Layer 1: quaternions, the manifolds R³×S³×R¹ (robot) and R³×S³ (object pose), frames.

``quaternion`` holds the algebra (w, x, y, z; Hamilton), ``manifold`` Exp/Log/transport in
left-trivialized coordinates, ``frames`` the rigid motions that task parameters apply.
"""

from skillseq.geometry import frames, manifold, quaternion

__all__ = ["frames", "manifold", "quaternion"]
