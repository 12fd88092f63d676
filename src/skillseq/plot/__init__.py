"""Figures of skills, reproductions and executions (layer 8: the only package that imports matplotlib).

    from skillseq.plot import plot_skill, plot_reproduction, plot_tracking
    plot_skill(grasp, demos, path="grasp.png")                  # the paper's Fig. 3, for 3-D data
    plot_reproduction(grasp, grasp.reproduce(state, goal), demos, state=state, path="reproduction.png")
    plot_tracking(planned, executed, dt=0.02, segments=[("grasp", 0, 90), ("place", 90, 180)])

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot: nothing is registered
in pyplot's global figure list, so nothing needs closing. With ``path`` the figure is also saved (PNG
unless the suffix names another format matplotlib writes; parent directories are created). In a
notebook the returned figure displays itself.

Component k has the same colour in every figure (:func:`component_colors`). Axes carry labels
(``Axes.get_label()``) so that scripts and tests can find them, and the component artists carry gids:
see each function's docstring.

Modules: :mod:`.style` (size, colours, saving), :mod:`.skill_figure` (the paper's Fig. 3) with
:mod:`.graph_layout` (where the HSMM's nodes go), :mod:`.reproduction` and :mod:`.tracking`.
"""

from skillseq.plot.reproduction import plot_reproduction
from skillseq.plot.skill_figure import plot_skill
from skillseq.plot.style import component_colors
from skillseq.plot.tracking import plot_tracking

__all__ = ["component_colors", "plot_reproduction", "plot_skill", "plot_tracking"]
