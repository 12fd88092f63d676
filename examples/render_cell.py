"""Render the simulated cell to a PNG (every object visible), or a video of a scripted task.

    python examples/render_cell.py [--out cell.png] [--seed 0] [--cap-state flat_left]
    python examples/render_cell.py --video a2 --out task2.mp4 [--seed 0]

The cap's state and defect flag are sampled from the seed unless given; a red dot on the cap's top
marks a defective cap, a green one a good cap. ``--video SEQUENCE`` runs one of the scripted skill
sequences (a1, a1_flat_left, a1_flat_right, a2, a2_flat_left, a2_flat_right) through the impedance
controller and writes an MP4 (or a GIF, by the suffix of ``--out``).
"""

from __future__ import annotations

import argparse

import numpy as np

from skillseq.sim import scene
from skillseq.sim.cell import Cell
from skillseq.sim.render import save_png


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="cell.png")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cap-state", choices=[s.value for s in scene.CapState], default=None)
    parser.add_argument("--defective", choices=["yes", "no"], default=None)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=960)
    parser.add_argument("--video", metavar="SEQUENCE", default=None, help="record a scripted task instead")
    args = parser.parse_args()
    if args.video:
        from skillseq.sim.render import record_scripted_task

        path, ok = record_scripted_task(args.video, args.seed, args.out, width=min(args.width, 640),
                                        height=min(args.height, 480))
        print(f"wrote {path} (scripted {args.video}, seed {args.seed}: {'success' if ok else 'FAILED'})")
        return
    defective = None if args.defective is None else args.defective == "yes"
    initial = scene.sample_initial_state(np.random.default_rng(args.seed), cap_state=args.cap_state,
                                         defective=defective)
    cell = Cell()
    cell.reset(initial)
    path = save_png(cell, args.out, args.width, args.height)
    print(f"wrote {path} (cap {initial.cap_state.value}, {'defective' if initial.defective else 'good'})")


if __name__ == "__main__":
    main()
