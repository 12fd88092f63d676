"""Render the simulated cell to a PNG (every object visible): the documented way to look at it.

    MUJOCO_GL=egl python examples/render_cell.py [--out cell.png] [--seed 0] [--cap-state flat_left]

The cap's state and defect flag are sampled from the seed unless given; a red dot on the cap's top
marks a defective cap, a green one a good cap.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from skillseq.sim import scene  # noqa: E402
from skillseq.sim.cell import Cell  # noqa: E402
from skillseq.sim.render import save_png  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="cell.png")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cap-state", choices=[s.value for s in scene.CapState], default=None)
    parser.add_argument("--defective", choices=["yes", "no"], default=None)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=960)
    args = parser.parse_args()
    defective = None if args.defective is None else args.defective == "yes"
    initial = scene.sample_initial_state(np.random.default_rng(args.seed), cap_state=args.cap_state,
                                         defective=defective)
    cell = Cell()
    cell.reset(initial)
    path = save_png(cell, args.out, args.width, args.height)
    print(f"wrote {path} (cap {initial.cap_state.value}, {'defective' if initial.defective else 'good'})")


if __name__ == "__main__":
    main()
