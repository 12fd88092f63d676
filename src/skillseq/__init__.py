"""skillseq: learn object-centric manipulation skills from demonstrations and sequence them into tasks.

An implementation of Rozo, Guo, Kupcsik et al., "Learning and Sequencing of Object-Centric Manipulation
Skills for Industrial Tasks" (IROS 2020): task-parameterized HSMMs on R³×S³×R¹, a modified Viterbi that
sees only the first and last observation, and a Riemannian linear quadratic tracker.

    import skillseq as ss
    demos = ss.load_demonstrations("demos/grasp.demos")
    grasp = ss.Skill.learn("grasp", demos, frames=["cap"], n_components=28, seed=0, branches=4)
    rep = grasp.reproduce(ss.State(robot, {"cap": cap_pose}), goal=goal_state)
"""

from skillseq import errors, geometry, planning, stats
from skillseq.demonstration import Demonstration, load_demonstrations, save_demonstrations
from skillseq.models.tphsmm import TPHSMM
from skillseq.skill import Reproduction, Skill
from skillseq.state import GLOBAL_FRAME, ROBOT_FRAME, State

__version__ = "0.1.0"

__all__ = ["Demonstration", "GLOBAL_FRAME", "ROBOT_FRAME", "Reproduction", "Skill", "State", "TPHSMM", "errors",
           "geometry", "load_demonstrations", "planning", "save_demonstrations", "stats"]
