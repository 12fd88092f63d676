"""Planning: modified HSMM Viterbi (eq. (3)), cascading of skill models, Riemannian LQT (math.md §9, §11, §12)."""

from skillseq.planning import lqt
from skillseq.planning.viterbi import ViterbiResult, hsmm_viterbi

__all__ = ["ViterbiResult", "hsmm_viterbi", "lqt"]
