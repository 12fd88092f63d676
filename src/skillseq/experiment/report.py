"""Step 6 of the main job: the tables (JSON-ready rows and markdown, this run's figures beside the paper's)
and the report folder's files."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from skillseq.archive import write_atomically
from skillseq.experiment.learning import SingleSkillResult, SkillRecord
from skillseq.experiment.specs import SEQUENCES, TASK_SPECS
from skillseq.experiment.trials import TrialRecord
from skillseq.sim.perception import PerceptionNoise


def tables(records: dict[str, SkillRecord], composed: dict, reproduction: dict, single: list[SingleSkillResult],
           trials: list[TrialRecord], quick: bool, noise: PerceptionNoise) -> dict:
    """All tables as JSON-ready data (rows of dicts); ``composed`` maps a Table III name to (task, t(Θ̂), t(s*))."""
    table1 = []
    for name, r in records.items():
        s = r.spec
        table1.append({"skill": name, "M": len(r.demonstrations), "M_paper": s.demonstrations,
                       "K": r.skill.model.n_components, "K_paper": s.components, "B": r.skill.info["branches"],
                       "B_paper": s.branches, "TP": list(s.frames), "TP_paper": list(s.paper_frames),
                       "t_theta": r.theta_seconds, "t_gamma": r.gamma_seconds, "t_theta_paper": s.paper_seconds[0],
                       "t_gamma_paper": s.paper_seconds[1], "t_demonstrations": r.demo_seconds, "cached": r.cached})
    table2 = []
    for name, row in reproduction.items():
        s = records[name].spec
        table2.append({"skill": name, **row, "T_paper": s.paper_horizon,
                       "s_star_paper": s.paper_times[0] if s.paper_times else None,
                       "u_star_paper": s.paper_times[1] if s.paper_times else None})
    table3 = []
    plan_times: dict[str, list[float]] = {}
    for trial in trials:
        for task_name, seconds in zip(SEQUENCES[trial.sequence], trial.plan_seconds):
            plan_times.setdefault(task_name, []).append(seconds)
    for spec in TASK_SPECS:
        task, seconds, plan_seconds = composed[spec.name]
        model = task.model
        times = plan_times.get(spec.name)
        table3.append({"sequence": spec.name, "K": model.n_components, "E": model.n_edges,
                       "K_i": len(model.initial_components), "K_f": len(model.final_components), "T": model.mean_length,
                       "t_compose": seconds, "t_plan": plan_seconds,
                       "t_plan_trials": float(np.mean(times)) if times else None, "paper": spec.paper})
    success = []
    for sequence in SEQUENCES:
        runs = [t for t in trials if t.sequence == sequence]
        causes = Counter(t.cause for t in runs if not t.success)
        success.append({"sequence": sequence, "skills": " + ".join(SEQUENCES[sequence]),
                        "trials": len(runs), "successes": sum(t.success for t in runs),
                        "successes_within_speed": sum(t.success and t.over_speed_seconds == 0 for t in runs),
                        "peak_speed_ratio": max((t.peak_speed_ratio for t in runs), default=None),
                        "causes": dict(causes.most_common()),
                        "selected_as_rule": sum(t.selected == t.rule for t in runs),
                        "chosen_as_true": sum(t.chosen_sequence == t.true_sequence for t in runs),
                        "selection_seconds": float(np.median([t.selection_seconds for t in runs])) if runs else None,
                        "wall_seconds": float(np.mean([t.wall_seconds for t in runs])) if runs else None,
                        "sim_seconds": float(np.mean([t.sim_seconds for t in runs])) if runs else None})
    trial_rows = [{k: v for k, v in asdict(t).items() if k != "trajectory"} for t in trials]
    return {"quick": quick, "perception": {"model": noise.describe(), **asdict(noise)},
            "table1": table1, "table2": table2, "table3": table3, "single_skill": [asdict(r) for r in single],
            "success": success, "trials": trial_rows}


def _f(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def render_markdown(tables: dict) -> str:
    """The report's tables as markdown (this run's figures beside the paper's)."""
    lines = ["## Table I — demonstrated skills (this run / paper)", "",
             "| skill | M | K | B | TP | t(Θ) [s] | t(Γ) [s] | demos [s] |", "|---|---|---|---|---|---|---|---|"]
    for r in tables["table1"]:
        tp = "{" + ", ".join(r["TP"]) + "}"
        if r["TP"] != r["TP_paper"]:
            tp += " / {" + ", ".join(r["TP_paper"]) + "}"
        demos = "cached" if r["cached"] else _f(r["t_demonstrations"], 0)
        lines.append(f"| {r['skill']} | {r['M']} / {r['M_paper']} | {r['K']} / {r['K_paper']} "
                     f"| {r['B']} / {r['B_paper']} | {tp} | {_f(r['t_theta'])} / {r['t_theta_paper']} "
                     f"| {_f(r['t_gamma'], 3)} / {r['t_gamma_paper']} | {demos} |")
    lines += ["", "## Table II — single-skill reproduction (this run / paper)", "",
              "| skill | T | t(s*) [s] | t(u*) [s] | branch right |", "|---|---|---|---|---|"]
    for r in tables["table2"]:
        lines.append(f"| {r['skill']} | {r['T']} / {r['T_paper'] or '–'} "
                     f"| {_f(r['s_star'], 3)} / {_f(r['s_star_paper'], 1)} "
                     f"| {_f(r['u_star'], 3)} / {_f(r['u_star_paper'], 1)} | {r['branch_right']}/{r['instances']} |")
    perception = tables["perception"]["model"]
    if tables["single_skill"]:
        lines += ["", f"Single-skill reproduction in the cell (one fresh precondition state per instance, perception: "
                  f"{perception}):", "", "| skill | instance | success | reason |", "|---|---|---|---|"]
        for r in tables["single_skill"]:
            lines.append(f"| {r['skill']} | {r['instance']} | {'yes' if r['success'] else 'no'} | {r['reason']} |")
    lines += ["", "## Table III — composed models (this run / paper)", "",
              "| a* | K | E | K_i | K_f | T | t(Θ̂) [s] | t(s*) [s] | t(s*) in the trials [s] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in tables["table3"]:
        p = r["paper"]
        lines.append(f"| {r['sequence']} | {r['K']} / {p['K']} | {r['E']} / {p['E']} | {r['K_i']} / {p['K_i']} "
                     f"| {r['K_f']} / {p['K_f']} | {r['T']} / {p['T']} | {_f(r['t_compose'], 3)} / {p['compose']} "
                     f"| {_f(r['t_plan'], 3)} / {p['plan']} | {_f(r['t_plan_trials'], 3)} |")
    lines += ["", f"## Task execution in the cell (Alg. 2, perception: {perception})", "",
              "| sequence | composed as | chosen = true | selected = rule | successes | of them within the joint "
              "speed limits | largest joint speed / limit | failure causes | wall [s] | simulated [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in tables["success"]:
        causes = "; ".join(f"{cause} ×{n}" for cause, n in r["causes"].items()) or "–"
        lines.append(f"| {r['sequence']} | {r['skills']} | {r['chosen_as_true']}/{r['trials']} "
                     f"| {r['selected_as_rule']}/{r['trials']} | {r['successes']}/{r['trials']} "
                     f"| {r['successes_within_speed']}/{r['successes']} | {_f(r['peak_speed_ratio'], 2)} | {causes} "
                     f"| {_f(r['wall_seconds'], 1)} | {_f(r['sim_seconds'], 1)} |")
    return "\n".join(lines) + "\n"


def write_json(path: Path, data: dict) -> Path:
    """``data`` as indented JSON at ``path``, written atomically."""
    import json

    text = json.dumps(data, indent=1).encode()
    return write_atomically(path, lambda stream: stream.write(text))


def write_report(out: Path, tables: dict, markdown: str, records: dict[str, SkillRecord],
                 trials: list[TrialRecord], progress: bool) -> list[Path]:
    """Tables (md, JSON), one Fig.-3-style figure per skill, planned vs executed per sequence; the files."""
    from skillseq import plot

    files = [out / "tables.md", out / "tables.json"]
    write_atomically(files[0], lambda stream: stream.write(markdown.encode()))
    write_json(files[1], tables)
    for name, record in tqdm(records.items(), desc="figures", unit="skill", disable=not progress):
        path = out / "figures" / f"skill_{name}.png"
        plot.plot_skill(record.skill, record.demonstrations, path=path)
        files.append(path)
    for trial in trials:
        if trial.trajectory is None:
            continue
        path = out / "figures" / f"tracking_{trial.sequence.replace(chr(39), 'p')}.png"
        plot.plot_tracking(trial.trajectory.planned, trial.trajectory.executed, dt=0.02, path=path,
                           segments=list(trial.trajectory.segments),
                           title=f"{trial.sequence} (seed {trial.seed}): "
                                 f"{'success' if trial.success else trial.reason}")
        files.append(path)
    files += [Path(t.video) for t in trials if t.video]
    return files
