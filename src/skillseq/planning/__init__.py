"""Planning: modified HSMM Viterbi (eq. (3)), the one planning path of a TP-HSMM, cascading of skill models
(Alg. 1, eq. (4)-(5)) and the Riemannian LQT (paper §V-A.2); docs/theory.md explains each."""

from skillseq.planning import lqt
from skillseq.planning.plan import ComponentPlan, decode_components, plan_components
from skillseq.planning.viterbi import ViterbiResult, hsmm_viterbi

__all__ = ["ComponentPlan", "ViterbiResult", "decode_components", "hsmm_viterbi", "lqt", "plan_components"]
