"""Sequence selection with the seven e-bike skills: agreement with the rule and time per selection.

    python bench/selection.py SKILLS_DIR [--states 200] [--json out.json]

SKILLS_DIR holds grasp.skill … insert.skill as learned by the main job (`skillseq demo` writes them to
REPORT/skills/). Initial states are drawn as in the main job's trials (seeded; standing, flat-left and
flat-right caps in turn, good and defective alternating; the robot at a random start above the work area;
perception noise at its default 1 cm, 3° RMS). The goal is the inspection's: Task-1 (good cap) the cap on
the peg, Task-2 (defective) the cap in the container (`skillseq.sim.tasks.task_goal`). The selected
sequence, as the main job completes it (`skillseq.experiment.select_task_sequence`: Task-1 begins with the
peg preparation pick·insert, which no goal can select, unless the selection begins with it itself), is
compared with the rule `skillseq.sim.tasks.sequence_for` (docs/selection.md).

Times are CPU seconds of the selecting process (one BLAS thread), so that other load on the machine does
not count; the first selection composes the prefixes (cold cache), the rest reuse them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import skillseq as ss  # noqa: E402
from skillseq.experiment import select_task_sequence  # noqa: E402
from skillseq.sim import skills as sim_skills  # noqa: E402
from skillseq.sim.cell import Cell  # noqa: E402
from skillseq.sim.demonstrator import random_start_pose  # noqa: E402
from skillseq.sim.perception import Perception  # noqa: E402
from skillseq.sim.scene import CapState, sample_initial_state  # noqa: E402
from skillseq.sim.tasks import sequence_for, task_goal  # noqa: E402

SKILL_NAMES = ("grasp", "re_orient", "translate", "attach", "drop", "pick", "insert")


def rule_names(cap_state: CapState, defective: bool) -> tuple[str, ...]:
    """The rule's skill names (Task-1 with its peg preparation)."""
    return tuple(skill for skill, _ in sim_skills.TASK_SEQUENCES[sequence_for(cap_state, defective)])


def observed_state(seed: int, cell: Cell) -> tuple[ss.State, CapState, bool]:
    """The seed's initial state as the main job's trial observes it (robot at its random start, noisy objects)."""
    rng = np.random.default_rng(seed)
    cap_state, defective = list(CapState)[seed % 3], (seed // 3) % 2 == 1
    initial = sample_initial_state(rng, cap_state=cap_state, defective=defective)
    cell.reset(initial)
    first = sim_skills.TASK_SEQUENCES[sequence_for(cap_state, defective)][0][0]
    robot = np.r_[random_start_pose(rng, first), initial.gripper_width]
    return ss.State(robot, Perception(cell, seed).object_poses()), cap_state, defective


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("skills", type=Path)
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--ablation-states", type=int, default=60,
                        help="states for the run without the empty-hand rule (free_gripper=None)")
    arguments = parser.parse_args()
    skills = [ss.Skill.load(arguments.skills / f"{name}.skill") for name in SKILL_NAMES]
    library = ss.SkillLibrary(skills)
    cell = Cell()
    rows, seconds, counts = [], [], Counter()
    for seed in range(arguments.states):
        state, cap_state, defective = observed_state(seed, cell)
        goal = task_goal("task2" if defective else "task1")
        start = time.process_time()
        selection = library.select(state, goal, max_length=4)
        seconds.append(time.process_time() - start)
        _, chosen = select_task_sequence(library, state, defective)      # the main job's task logic
        counts.update({key: getattr(selection.counts, key) for key in selection.counts.__dataclass_fields__})
        expected = rule_names(cap_state, defective)
        best = chosen or None
        gap = selection[0].log_likelihood - selection[1].log_likelihood if len(selection) > 1 else None
        rows.append({"seed": seed, "cap_state": cap_state.value, "defective": defective, "rule": list(expected),
                     "selected": list(best) if best else None, "agree": best == expected,
                     "candidates": [["·".join(c.names), round(c.log_likelihood, 2)] for c in selection[:3]], "gap": gap,
                     "seconds": seconds[-1]})
    agree = sum(row["agree"] for row in rows)
    warm = np.array(seconds[1:])
    summary = {"states": len(rows), "agree": agree, "cold_seconds": seconds[0],
               "median_seconds": float(np.median(warm)), "p90_seconds": float(np.quantile(warm, 0.9)),
               "max_seconds": float(warm.max()), "counts_total": dict(counts),
               "counts_per_selection": {key: value / len(rows) for key, value in counts.items()}}
    by_case = Counter((row["cap_state"], row["defective"], row["agree"]) for row in rows)
    print(f"selected = rule in {agree}/{len(rows)} states; CPU time per selection: cold {seconds[0] * 1e3:.0f} ms, "
          f"median {summary['median_seconds'] * 1e3:.1f} ms, 90% {summary['p90_seconds'] * 1e3:.1f} ms, "
          f"max {summary['max_seconds'] * 1e3:.1f} ms")
    print("| cap | task | states | selected = rule | selected (most common) | candidates scored (mean) |")
    print("|---|---|---|---|---|---|")
    for cap_state in CapState:
        for defective in (False, True):
            group = [r for r in rows if r["cap_state"] == cap_state.value and r["defective"] == defective]
            common = Counter("·".join(r["selected"] or ["none"]) for r in group).most_common(1)[0][0]
            print(f"| {cap_state.value} | {'Task-2' if defective else 'Task-1'} | {len(group)} "
                  f"| {by_case[(cap_state.value, defective, True)]} | {common} "
                  f"| {np.mean([len(r['candidates']) for r in group]):.2f} |")
    print("search per selection (mean):", {k: round(v, 1) for k, v in summary["counts_per_selection"].items()})
    gaps = [r["gap"] for r in rows if r["gap"] is not None]
    if gaps:
        print(f"score gap best − second where there is a second candidate: {len(gaps)} states, "
              f"min {min(gaps):.1f}, median {np.median(gaps):.1f} nats")
    for row in rows:
        if not row["agree"]:
            print("disagrees:", row)
    # ablation: every precondition tested as a held one (the pose in every frame), no empty-hand rule
    strict = ss.SkillLibrary(skills, ss.SelectionOptions(free_gripper=None))
    outcomes = Counter()
    for seed in range(arguments.ablation_states):
        state, cap_state, defective = observed_state(seed, cell)
        selection = strict.select(state, task_goal("task2" if defective else "task1"), max_length=4)
        outcomes[(cap_state.value, "Task-2" if defective else "Task-1",
                  "·".join(selection[0].names) if len(selection) else "none")] += 1
    summary["ablation_free_gripper_none"] = {" ".join(key): value for key, value in sorted(outcomes.items())}
    print(f"without the empty-hand rule ({arguments.ablation_states} states): "
          + "; ".join(f"{' '.join(key)}: {value}" for key, value in sorted(outcomes.items())))
    if arguments.json:
        arguments.json.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
