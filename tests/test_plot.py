"""Figures (skillseq.plot): files written, the artists drawn, errors, and the layering of matplotlib."""

import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.patches import Circle, Ellipse  # noqa: E402

import skillseq as ss  # noqa: E402
from skillseq import cli, plot, synthetic  # noqa: E402
from skillseq.errors import InvalidInput, UnknownFrame  # noqa: E402
from skillseq.geometry import frames  # noqa: E402
from skillseq.plot import graph_layout  # noqa: E402

K = 8
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demos():
    return synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)


@pytest.fixture(scope="module")
def learned(demos):
    return ss.Skill.learn("grasp", demos, frames=["cap"], n_components=K, seed=0, branches=2)


@pytest.fixture(scope="module")
def loaded(learned, tmp_path_factory):
    skill = ss.Skill.load(learned.save(tmp_path_factory.mktemp("skill") / "grasp.skill"))
    assert skill.training is None
    return skill


@pytest.fixture(scope="module")
def situation():
    rng = np.random.default_rng(3)
    cap, start = synthetic.random_object_pose(rng), synthetic.random_start_state(rng)
    goal = np.r_[frames.to_world(cap, synthetic.SIDE.grasp), synthetic.CLOSED_WIDTH]
    return ss.State(start, {"cap": cap}), goal


def _axes(figure, label):
    (axes,) = [axes for axes in figure.axes if axes.get_label() == label]
    return axes


def _gids(axes, kind, prefix):
    return sorted(patch.get_gid() for patch in axes.patches
                  if isinstance(patch, kind) and (patch.get_gid() or "").startswith(prefix))


def _assert_png(path: Path):
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000


def test_skill_figure_of_a_learned_skill(learned, demos, tmp_path):
    path = tmp_path / "figures" / "skill.png"             # parent directories are created
    figure = plot.plot_skill(learned, demos, path=path)
    _assert_png(path)
    assert figure.get_size_inches() * figure.dpi == pytest.approx((1600, 900))
    for label in ("projection xy", "projection xz"):
        axes = _axes(figure, label)
        assert _gids(axes, Ellipse, "ellipse ") == sorted(f"ellipse {k}" for k in range(K))
        # every demonstration sample is one dot, coloured by its decoded component
        (dots,) = axes.collections
        assert len(dots.get_offsets()) == sum(demo.n_samples for demo in demos)
    graph = _axes(figure, "graph")
    assert _gids(graph, Circle, "node ") == sorted(f"node {k}" for k in range(K))
    assert _gids(graph, Circle, "final ") == sorted(f"final {k}" for k in learned.model.final_components)
    assert len(_axes(figure, "durations").lines) == K
    assert "K = 8" in figure._suptitle.get_text() and "2 branches" in figure._suptitle.get_text()


def test_skill_figure_of_a_loaded_skill_with_and_without_demonstrations(loaded, demos, tmp_path):
    with_demos = plot.plot_skill(loaded, demos)       # decoded without training sequences
    without = plot.plot_skill(loaded, None, path=tmp_path / "without.png")
    _assert_png(tmp_path / "without.png")
    assert len(_axes(with_demos, "projection xz").collections) == 1
    assert len(_axes(without, "projection xz").collections) == 0
    assert len(_gids(_axes(without, "projection xz"), Ellipse, "ellipse ")) == K
    assert len(_gids(_axes(without, "graph"), Circle, "node ")) == K


def test_branches_sit_in_separate_rows_of_the_graph():
    """The HSMM of the paper's Fig. 3 (0-based): initial 3, branches 3 → 0 → 4 and 3 → 2 → 1."""
    trans = np.zeros((5, 5))
    trans[3, 0], trans[3, 2], trans[0, 4], trans[2, 1] = 0.6, 0.4, 1.0, 1.0
    column, row = graph_layout.layers(trans, np.array([3]))
    np.testing.assert_array_equal(column, [1, 2, 1, 0, 2])
    assert row[3] == 0 and np.sign(row[0]) == np.sign(row[4]) == -np.sign(row[2]) == -np.sign(row[1]) != 0


def test_long_chains_wrap_into_bands():
    column, row = np.arange(24), np.zeros(24)
    positions, adjacent = graph_layout.positions(column, row)
    assert len(np.unique(positions[:, 1])) > 1
    assert all(adjacent(h, h + 1) for h in range(23))       # consecutive nodes are neighbours, also across bands
    steps = np.diff(positions, axis=0)
    # a step is along a band (horizontal) or down into the next band (vertical): a snake, no long jumps back
    assert np.all((steps[:, 0] == 0) != (steps[:, 1] == 0))


def test_unknown_frames_are_reported(learned, demos, situation):
    state, goal = situation
    with pytest.raises(UnknownFrame, match="'plate'.*grasp.*cap"):
        plot.plot_skill(learned, demos, frame="plate")
    reproduction = learned.reproduce(state, goal=goal)
    with pytest.raises(UnknownFrame, match="'plate'"):
        plot.plot_reproduction(learned, reproduction, demos, frame="plate", state=state)
    with pytest.raises(InvalidInput, match="state"):
        plot.plot_reproduction(learned, reproduction, demos, frame="cap")


def test_reproduction_figure(learned, loaded, demos, situation, tmp_path):
    state, goal = situation
    reproduction = learned.reproduce(state, goal=goal)
    figure = plot.plot_reproduction(learned, reproduction, demos, state=state, path=tmp_path / "rep.png")
    _assert_png(tmp_path / "rep.png")
    labels = {axes.get_label() for axes in figure.axes}
    assert {"x", "y", "z", "rx", "ry", "rz", "angle", "gripper"} <= labels
    x = _axes(figure, "x")
    np.testing.assert_allclose(x.lines[-1].get_ydata(), reproduction.states[:, 0])   # the reference, on top
    # per segment of s*: one μ ± σ band (a fill) and one shaded span (a rectangle)
    assert len(x.collections) == len(x.patches) == len(reproduction.segments)
    loaded_reproduction = loaded.reproduce(state, goal=goal)
    bare = plot.plot_reproduction(loaded, loaded_reproduction)
    assert len(_axes(bare, "x").lines) == 1 + len(loaded_reproduction.segments)      # reference + segment means


def test_a_reproduction_of_another_skill_is_refused(learned, situation):
    state, goal = situation
    small = ss.Skill.learn("reach", synthetic.approach_demonstrations(4, seed=1), frames=["cap"], n_components=3)
    with pytest.raises(InvalidInput, match="component"):
        plot.plot_reproduction(small, learned.reproduce(state, goal=goal))


def test_tracking_figure(learned, situation, tmp_path):
    state, goal = situation
    planned = learned.reproduce(state, goal=goal).states
    executed = planned.copy()
    executed[:, 0] += 0.002                                  # 2 mm off in x
    segments = [("grasp", 0, 60), ("lift", 60, len(planned))]
    figure = plot.plot_tracking(planned, executed[:-5], learned.dt, path=tmp_path / "track.png", segments=segments,
                                title="one run")
    _assert_png(tmp_path / "track.png")
    error = _axes(figure, "position error").lines[0].get_ydata()
    assert len(error) == len(planned) - 5
    np.testing.assert_allclose(error, 2.0, atol=1e-9)
    names = {text.get_text() for text in _axes(figure, "x").texts}
    assert names == {"grasp", "lift"}
    with pytest.raises(InvalidInput, match=r"segments\[1\]"):
        plot.plot_tracking(planned, executed, learned.dt, segments=[("grasp", 0, 60), ("lift", 60, 10_000)])
    with pytest.raises(InvalidInput, match="dt"):
        plot.plot_tracking(planned, executed, 0.0)
    with pytest.raises(InvalidInput, match="executed_states"):
        plot.plot_tracking(planned, executed[:, :7], learned.dt)


def test_figures_refuse_formats_matplotlib_cannot_write(learned, tmp_path):
    with pytest.raises(InvalidInput, match=r"\.xyz"):
        plot.plot_skill(learned, path=tmp_path / "skill.xyz")


def test_component_colours_are_distinct_and_deterministic():
    for n in (1, 8, 10, 11, 30, 60):
        colors = plot.component_colors(n)
        assert colors.shape == (n, 4)
        assert len(np.unique(colors.round(6), axis=0)) == n
        np.testing.assert_array_equal(colors, plot.component_colors(n))


def test_cli_show_writes_the_figure(learned, demos, tmp_path, capsys):
    skill_path = learned.save(tmp_path / "grasp.skill")
    demos_path = ss.save_demonstrations(tmp_path / "grasp.demos", demos)
    assert cli.main(["show", str(skill_path), "--figure", str(tmp_path / "out.png"), "--demos", str(demos_path)]) == 0
    _assert_png(tmp_path / "out.png")
    assert "figure -> " in capsys.readouterr().out
    assert cli.main(["show", str(skill_path), "--demos", str(demos_path)]) == cli.EXIT_BAD_INPUT
    assert "--figure" in capsys.readouterr().err


def test_matplotlib_stays_out_of_the_library_below_layer_8():
    """``import skillseq`` loads neither matplotlib nor skillseq.plot, and no module outside plot/ imports matplotlib."""
    code = "import sys, skillseq; assert 'matplotlib' not in sys.modules and 'skillseq.plot' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
    package = Path(ss.__file__).parent
    importers = sorted(str(path.relative_to(package)) for path in package.rglob("*.py")
                       if any(line.lstrip().startswith(("import matplotlib", "from matplotlib"))
                              for line in path.read_text().splitlines()))
    assert importers and all(name.startswith("plot/") for name in importers)
