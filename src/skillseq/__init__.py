"""skillseq: learn object-centric manipulation skills from demonstrations and sequence them into tasks.

An implementation of Rozo, Guo, Kupcsik et al., "Learning and Sequencing of Object-Centric Manipulation
Skills for Industrial Tasks" (IROS 2020): task-parameterized HSMMs on R³×S³×R¹, a modified Viterbi that
sees only the first and last observation, and a Riemannian linear quadratic tracker.

    import skillseq as ss
    demos = ss.load_demonstrations("demos/grasp.demos")
    grasp = ss.Skill.learn("grasp", demos, frames=["cap"], n_components=28, seed=0, branches=4)
    rep = grasp.reproduce(ss.State(robot, {"cap": cap_pose}), goal=goal_state)
    task = ss.Task.compose([grasp, attach])            # Alg. 1: one composed TP-HSMM (ss.CascadeOptions)
    plan = task.plan(state, goal=goal_state)           # s*, one segment per skill
    result = ss.execute(task, env, goal=goal_state)    # Alg. 2 on any ss.Environment
    best = ss.select_sequence(skills, state, ss.Goal(objects={"cap": ss.ObjectGoal(pose)}))[0]   # choose a*
"""

from skillseq import errors, geometry, planning, stats
from skillseq.demonstration import Demonstration, load_demonstrations, save_demonstrations
from skillseq.execution import (Environment, ExecutionResult, Reference, ReplanOptions, SkillExecution, TrackResult,
                                execute)
from skillseq.goal import Goal, ObjectGoal
from skillseq.models.learning import LearningOptions
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.cascade import CascadeOptions
from skillseq.planning.lqt import TrackingOptions
from skillseq.selection import Candidate, Selection, SelectionOptions, SkillLibrary, select_sequence
from skillseq.skill import Reproduction, Skill
from skillseq.state import GLOBAL_FRAME, ROBOT_FRAME, State
from skillseq.task import Plan, SkillSegment, Task

__version__ = "0.1.0"

__all__ = ["CascadeOptions", "Candidate", "Demonstration", "Environment", "ExecutionResult", "GLOBAL_FRAME", "Goal",
           "LearningOptions", "ObjectGoal", "Plan", "ROBOT_FRAME", "Reference", "ReplanOptions", "Reproduction", "Selection",
           "SelectionOptions", "Skill", "SkillExecution", "SkillLibrary", "SkillSegment", "State", "TPHSMM", "Task",
           "TrackResult", "TrackingOptions", "errors", "execute", "geometry", "load_demonstrations", "planning",
           "save_demonstrations", "select_sequence", "stats"]
