"""The tracking and goal-conditioning options shared by ``skillseq plan`` and ``skillseq run``."""

from __future__ import annotations

import argparse


def tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """Add every :class:`~skillseq.planning.lqt.TrackingOptions` field and the goal conditioning to ``parser``."""
    from skillseq.planning.lqt import TrackingOptions
    from skillseq.planning.lqt.options import B_MODES, FIRST_NOMINALS
    defaults = TrackingOptions()
    parser.add_argument("--control-weight", type=float, default=defaults.control_weight,
                        help=f"r of the LQT's control cost R = r I: larger is smoother and slower (default "
                        f"{defaults.control_weight:g})")
    parser.add_argument("--terminal-velocity-weight", type=float, default=defaults.terminal_velocity_weight,
                        help=f"q_v of the LQT's final velocity cost: larger brings the reference to rest (default "
                        f"{defaults.terminal_velocity_weight:g})")
    parser.add_argument("--b-mode", choices=B_MODES, default=defaults.b_mode,
                        help=f"the LQT's input matrix: paper = [0; dt I] as printed, exact = [dt²/2 I; dt I] "
                        f"(default {defaults.b_mode})")
    parser.add_argument("--max-passes", type=int, default=defaults.max_passes,
                        help=f"Riccati passes at most (default {defaults.max_passes})")
    parser.add_argument("--lqt-tol", type=float, default=defaults.tol,
                        help=f"the LQT's convergence threshold on the nominal change (default {defaults.tol:g})")
    parser.add_argument("--lqt-first-nominal", choices=FIRST_NOMINALS, default=defaults.first_nominal,
                        help="nominal of the LQT's first pass: start = the observed state, means = the planned "
                        "means, best = both, the lower cost kept, auto = best with velocity targets, start without "
                        f"(default {defaults.first_nominal})")
    from skillseq.planning.plan import GoalConditioning
    goal = GoalConditioning()
    parser.add_argument("--no-goal-conditioning", action="store_true",
                        help="the paper's behaviour: the goal only chooses s*, the reference ends at the last "
                        "component's mean (default: the last segment is conditioned on the goal and ends there)")
    parser.add_argument("--goal-position-std", type=float, default=goal.position_std,
                        help=f"metres; the goal's standard deviation in position when conditioning on it (default "
                        f"{goal.position_std:g})")
    parser.add_argument("--goal-orientation-std", type=float, default=goal.orientation_std,
                        help=f"S³-rad; the goal's standard deviation in orientation (default {goal.orientation_std:g})")


def tracking_options(arguments: argparse.Namespace):
    """The :class:`~skillseq.planning.lqt.TrackingOptions` of the parsed command line."""
    from skillseq.planning.lqt import TrackingOptions
    return TrackingOptions(control_weight=arguments.control_weight,
                           terminal_velocity_weight=arguments.terminal_velocity_weight, b_mode=arguments.b_mode,
                           max_passes=arguments.max_passes, tol=arguments.lqt_tol,
                           first_nominal=arguments.lqt_first_nominal)


def goal_conditioning(arguments: argparse.Namespace):
    """The :class:`~skillseq.planning.plan.GoalConditioning` of the parsed command line."""
    from skillseq.planning.plan import GoalConditioning
    return GoalConditioning(enabled=not arguments.no_goal_conditioning, position_std=arguments.goal_position_std,
                            orientation_std=arguments.goal_orientation_std)
