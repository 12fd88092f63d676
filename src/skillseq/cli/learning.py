"""``skillseq learn``, ``compose`` and ``show``: skill and task files from demonstrations and skills."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.models.initialization import FEATURE_SCALINGS
from skillseq.models.learning import COVARIANCE_STRUCTURES, INITIALIZATIONS, LearningOptions
from skillseq.planning.cascade import DIVERGENCES, TRANSITION_WEIGHTINGS, CascadeOptions


def add_learn(commands) -> None:
    """The ``learn`` command: a skill file from demonstrations."""
    learn = commands.add_parser("learn", help="learn a skill from a demonstrations file or directory")
    learn.add_argument("demos", type=Path, help="a .demos file or a directory of them")
    learn.add_argument("--name", required=True, help="name of the skill (e.g. grasp)")
    learn.add_argument("--frames", required=True, nargs="+", help="task parameters: object names, r (robot), g (world)")
    learn.add_argument("--components", type=int, default=None,
                       help="number of components K (default: chosen by BIC)")
    learn.add_argument("--branches", type=int, default=None,
                       help="number of skill instances B (default: found from the demonstrations' end poses)")
    learn.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    defaults = LearningOptions()
    learn.add_argument("--max-iterations", type=int, default=defaults.max_iterations,
                       help=f"EM iterations at most (default {defaults.max_iterations})")
    learn.add_argument("--tol", type=float, default=defaults.tol,
                       help=f"EM stops when the relative log-likelihood gain is below this (default {defaults.tol:g})")
    learn.add_argument("--regularization", type=float, nargs=7, metavar="VAR", default=None,
                       help="variance floor per tangent coordinate: x y z (m²), 3 orientation (S³-rad²), gripper "
                       f"(m²) (default {' '.join(f'{v:g}' for v in defaults.regularization)})")
    learn.add_argument("--min-duration-std", type=float, default=defaults.min_duration_std,
                       help=f"σ_min of the durations in steps (default {defaults.min_duration_std:g})")
    learn.add_argument("--initialization", choices=INITIALIZATIONS, default=defaults.initialization,
                       help="multi-branch start: one chain per instance found from the end poses, or k-means++ "
                       f"on all samples (default {defaults.initialization})")
    learn.add_argument("--feature-scaling", choices=FEATURE_SCALINGS, default=defaults.feature_scaling,
                       help=f"scaling of the k-means++ features of --initialization kmeans (default {defaults.feature_scaling})")
    learn.add_argument("--velocities", action="store_true",
                       help="learn every factor on the pose and its velocity (the tangent bundle; the reproduction "
                       "then follows the demonstrated speed); default: the paper's position-only model")
    learn.add_argument("--covariance-structure", choices=COVARIANCE_STRUCTURES, default=defaults.covariance_structure,
                       help="factor covariances: full, or blocks (position, orientation and gripper uncorrelated); "
                       f"auto: blocks with --velocities, full without (default {defaults.covariance_structure})")
    learn.add_argument("-o", "--output", type=Path, required=True, help="skill file to write")
    learn.set_defaults(run=_learn)


def add_compose(commands) -> None:
    """The ``compose`` command: a task file from skill files (Alg. 1)."""
    compose = commands.add_parser("compose", help="cascade skills into one task model (the paper's Alg. 1)")
    compose.add_argument("skills", type=Path, nargs="+", help=".skill files in task order")
    compose.add_argument("--weighting", choices=TRANSITION_WEIGHTINGS, default=CascadeOptions.transition_weighting,
                         help=f"transition weighting between skills (eq. 4; default {CascadeOptions.transition_weighting})")
    compose.add_argument("--temperature", type=float, default=CascadeOptions.temperature,
                         help=f"τ of eq. (4) (default {CascadeOptions.temperature:g})")
    compose.add_argument("--divergence", choices=DIVERGENCES, default=CascadeOptions.divergence,
                         help=f"KL between condition GMMs (default {CascadeOptions.divergence})")
    compose.add_argument("--prune-below", type=float, default=CascadeOptions.prune_below,
                         help="eq. (4) weights below this become 0 (default 0: no pruning)")
    compose.add_argument("--anchor", action="append", default=[], metavar="ENTITY=FRAME",
                         help="anchor frame of eq. (5) for an entity (repeatable)")
    compose.add_argument("-o", "--output", type=Path, required=True, help="task file to write")
    compose.set_defaults(run=_compose)


def add_show(commands) -> None:
    """The ``show`` command: a summary (and figure) of a skill or task file."""
    show = commands.add_parser("show", help="print a summary of a skill or task file")
    show.add_argument("skill", type=Path, help="a .skill or .task file")
    show.add_argument("--figure", type=Path, metavar="PATH", help="also write the skill figure (components, HSMM "
                      "graph, durations; needs matplotlib) to this PNG")
    show.add_argument("--demos", type=Path, metavar="DEMOS", help="a .demos file or directory to draw in the figure")
    show.set_defaults(run=_show)


def _learn(arguments: argparse.Namespace) -> int:
    from skillseq.demonstration import load_demonstrations
    from skillseq.skill import Skill
    demos = load_demonstrations(arguments.demos)
    start = time.perf_counter()
    regularization = LearningOptions().regularization if arguments.regularization is None else arguments.regularization
    options = LearningOptions(max_iterations=arguments.max_iterations, tol=arguments.tol, regularization=regularization,
                              min_duration_std=arguments.min_duration_std, initialization=arguments.initialization,
                              feature_scaling=arguments.feature_scaling, velocities=arguments.velocities,
                              covariance_structure=arguments.covariance_structure)
    skill = Skill.learn(arguments.name, demos, arguments.frames, arguments.components, seed=arguments.seed,
                        branches=arguments.branches, options=options)
    skill.save(arguments.output)
    print(f"learned '{skill.name}' from {len(demos)} demonstrations in {time.perf_counter() - start:.2f} s: "
          f"{_summary(skill)} -> {arguments.output}")
    return 0


def _compose(arguments: argparse.Namespace) -> int:
    from skillseq.skill import Skill
    from skillseq.task import Task
    skills = [Skill.load(path) for path in arguments.skills]
    start = time.perf_counter()
    anchors = {}
    for anchor in arguments.anchor:
        entity, separator, frame = anchor.partition("=")
        if not separator or not entity or not frame:
            raise InvalidInput(f"--anchor: expected ENTITY=FRAME, got {anchor!r}")
        anchors[entity] = frame
    options = CascadeOptions(temperature=arguments.temperature, divergence=arguments.divergence,
                             transition_weighting=arguments.weighting, prune_below=arguments.prune_below,
                             anchors=anchors)
    task = Task.compose(skills, options)
    task.save(arguments.output)
    model = task.model
    print(f"composed {' · '.join(skill.name for skill in skills)} in {time.perf_counter() - start:.3f} s: "
          f"K = {model.n_components}, {model.n_edges} edges, {len(model.initial_components)} initial and "
          f"{len(model.final_components)} final components, mean length {model.mean_length} steps "
          f"-> {arguments.output}")
    return 0


def _show(arguments: argparse.Namespace) -> int:
    from skillseq.errors import InvalidModelFile
    from skillseq.skill import Skill
    from skillseq.task import Task
    if arguments.demos is not None and arguments.figure is None:
        raise InvalidInput("--demos: only used to draw the figure; give --figure PATH too")
    try:
        skill = Skill.load(arguments.skill)
        print(f"{arguments.skill}: skill '{skill.name}': {_summary(skill)}")
        for line in _selection_lines(skill.info):
            print(line)
    except InvalidModelFile as exc:
        if "'task' file" not in str(exc):
            raise
        task = Task.load(arguments.skill)
        skill = Skill(name=" · ".join(task.names), model=task.model, dt=task.dt, conditions=task.conditions)
        print(f"{arguments.skill}: task {' · '.join(task.names)} ({len(task.skills)} skills, "
              f"{task.options.transition_weighting} transition weighting): {_summary(skill)}")
        for position, part in enumerate(task.skills):
            print(f"  {position}: skill '{part.name}': {_summary(part)}")
    model = skill.model
    print("| component | duration mean [steps] | duration std | successors | exit |")
    print("|---|---|---|---|---|")
    for k in range(model.n_components):
        successors = ", ".join(f"{j} ({model.trans[k, j]:.2f})" for j in np.flatnonzero(model.trans[k]))
        print(f"| {k} | {model.duration_mean[k]:.1f} | {model.duration_std[k]:.1f} | {successors or '-'} | "
              f"{model.exit[k]:.2f} |")
    if arguments.figure is not None:
        from skillseq.demonstration import load_demonstrations
        try:
            from skillseq.plot import plot_skill
        except ModuleNotFoundError as exc:
            raise InvalidInput(f"--figure needs matplotlib: pip install 'skillseq[plot]' ({exc})") from None
        demos = load_demonstrations(arguments.demos) if arguments.demos is not None else None
        plot_skill(skill, demos, path=arguments.figure)
        print(f"figure -> {arguments.figure}")
    return 0


def _selection_lines(info: dict) -> list[str]:
    """How B and K were chosen (Skill.info), one line each; nothing for a skill learned with both given."""
    lines = []
    if "branch_candidates" in info:
        tried = "; ".join(f"B={c['B']}: BIC {c['bic']:.1f}, separation "
                          f"{'-' if c['separation'] is None else format(c['separation'], '.1f')}, smallest {c['smallest']}"
                          for c in info["branch_candidates"])
        lines.append(f"branches: {info['branches']} found from the demonstrations ({tried})")
    elif "branches" in info:
        lines.append(f"branches: {info['branches']} (given)")
    if "component_bic" in info:
        tried = "; ".join(f"K={k}: {score:.1f}" for k, score in info["component_bic"])
        best = min(info["component_bic"], key=lambda pair: pair[1])[0]
        lines.append(f"components: K = {best} chosen by BIC ({tried})")
    elif info.get("n_components_requested") is not None:
        lines.append(f"components: {info['n_components_requested']} requested")
    return lines


def _summary(skill) -> str:
    model = skill.model
    return (f"K = {model.n_components}, frames {list(model.frames)}, initial {model.initial_components.tolist()}, "
            f"final {model.final_components.tolist()}, {model.n_edges} edges, mean length {model.mean_length} steps "
            f"({model.mean_length * skill.dt:.2f} s)" + (", with velocity features" if model.has_velocities else ""))
