"""The ``skillseq`` command line.

    skillseq demo                                   the main job (see ``skillseq demo --help``)
    skillseq demos generate --skill grasp --count 35 --seed 0 --out DIR     (simulated cell)
    skillseq learn DEMOS --name grasp --frames cap --components 28 -o grasp.skill
    skillseq compose pick.skill insert.skill -o task.task
    skillseq plan task.task --state state.json --goal goal.json [--out reference.csv|.npz]
    skillseq select grasp.skill drop.skill ... --state state.json --goal goal.json    choose the sequence
    skillseq run report/ --sequence a2 --seed 7 [--video run.mp4]     one Alg. 2 run in the simulated cell
    skillseq run --task T.task --state s.json --goal g.json [--objects objects.json]   any task in the cell
    skillseq show grasp.skill [--figure fig.png [--demos DEMOS]]    a summary (and figure) of a skill or task file
    skillseq --version
    skillseq record --robot 172.16.0.2 --duration 8 --objects objects.json -o grasp.demos --append
                                                    kinesthetic demonstrations on a Franka (franka extra)

State files are JSON: ``{"robot": [x, y, z, qw, qx, qy, qz, gripper], "objects": {"cap": [x, y, z, qw, qx,
qy, qz], ...}}``; a goal file holds ``{"robot": [...]}`` (or just the 8-vector).

Every command prints one line ``skillseq: error: ...`` and exits with status 2 on bad input
(missing, corrupt or hostile files, unknown frames, wrong arguments — argparse's own errors included),
never a traceback. When a robot refuses or aborts a command (reflex, lost connection) it prints the same line
and exits with status 1. An internal failure (a bug) prints one line ``skillseq: internal error: ...`` and
exits with status 1; ``SKILLSEQ_DEBUG=1`` shows its traceback. An interrupt (Ctrl-C) exits with status 130.

The commands live by what they drive: :mod:`skillseq.cli.learning` (learn, compose, show: skill and task
files), :mod:`skillseq.cli.planning` (plan, select), :mod:`skillseq.cli.cell` (demo, demos generate, run: the
simulated cell), :mod:`skillseq.cli.robot` (record: a Franka); :mod:`skillseq.cli.app` holds the argparse
tree and the error handling, :mod:`skillseq.cli.inputs` the state, goal and object files, and
:mod:`skillseq.cli.tracking` the tracking options that plan and run share.
"""

from skillseq.cli.app import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, main
from skillseq.cli.inputs import read_goal, read_objects, read_state

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "main", "read_goal", "read_objects", "read_state"]
