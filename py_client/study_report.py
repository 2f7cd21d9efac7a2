"""The study's results: per-run summaries, results.csv, the figures and report.md.

Reads only what the runs wrote (``eval.jsonl``, ``metrics.jsonl``, ``done.json`` of each run
directory), so a report can be rebuilt at any time, from a partial study too: runs that have
not finished are listed with their progress, never averaged in.

Per run (``summarize_run``): samples (env steps), wall time, the final and best pose error on
the evaluation dataset (``eval/<eval_dataset>/pose_error``) and on the run's own training
dataset (``eval/pose_error``), success rates and global errors of the final evaluation, the
slope of the evaluation-dataset curve over the last quarter of the run, and alpha (adaptive) or
w_local (hier) at the end. The first env step at which that curve reached the spec's threshold
is added when the study is collected (``collect``), where the spec is known.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np

from py_client.stats import end_slope, first_reach, mean_ci, welch

#: Columns of results.csv, in order.
CSV_COLUMNS = [
    "phase",
    "config",
    "algo",
    "dataset",
    "seed",
    "iterations",
    "samples",
    "wall_s",
    "eval_pose_error_final",
    "eval_pose_error_best",
    "own_pose_error_final",
    "own_pose_error_best",
    "eval_success_rate",
    "own_success_rate",
    "eval_global_error",
    "own_global_error",
    "samples_to_threshold",
    "eval_slope_per_mstep",
    "alpha_end",
    "w_local_end",
    "run_dir",
]


def read_jsonl(path: Path) -> list[dict]:
    """The JSON lines of `path` ([] if missing); a torn last line (a run killed mid-write) is
    skipped."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def eval_key(dataset: str, metric: str) -> str:
    """eval.jsonl's key of `metric` on an extra evaluation dataset."""
    return f"eval/{dataset}/{metric}"


def curve(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, values) of `key` over eval.jsonl rows that have it."""
    pts = [(r["global_step"], r[key]) for r in rows if r.get(key) is not None]
    if not pts:
        return np.zeros(0), np.zeros(0)
    s, v = zip(*pts, strict=True)
    return np.asarray(s, np.float64), np.asarray(v, np.float64)


def summarize_run(run_dir: Path, trial_spec: dict, eval_dataset: str = "walk_eval") -> dict:
    """The results.csv row of a finished run directory."""
    evals = read_jsonl(run_dir / "eval.jsonl")
    metrics = read_jsonl(run_dir / "metrics.jsonl")
    if not evals or not metrics:
        raise ValueError(f"{run_dir}: no evaluations or metrics")
    ds = trial_spec.get("overrides", {}).get("eval_datasets", [eval_dataset])[0]
    last = evals[-1]
    steps, err = curve(evals, eval_key(ds, "pose_error"))
    _, own = curve(evals, "eval/pose_error")
    m_last = metrics[-1]
    row = {
        "phase": trial_spec["phase"],
        "config": trial_spec["config"],
        "algo": trial_spec["algo"],
        "dataset": trial_spec["dataset"],
        "seed": trial_spec["seed"],
        "iterations": int(m_last["iteration"]),
        "samples": int(m_last["global_step"]),
        "wall_s": float(m_last.get("perf/wall_time_s", math.nan)),
        "eval_pose_error_final": float(err[-1]) if err.size else math.nan,
        "eval_pose_error_best": float(err.min()) if err.size else math.nan,
        "own_pose_error_final": float(own[-1]) if own.size else math.nan,
        "own_pose_error_best": float(own.min()) if own.size else math.nan,
        "eval_success_rate": float(last.get(eval_key(ds, "success_rate"), math.nan)),
        "own_success_rate": float(last.get("eval/success_rate", math.nan)),
        "eval_global_error": float(last.get(eval_key(ds, "global_error"), math.nan)),
        "own_global_error": float(last.get("eval/global_error", math.nan)),
        "eval_slope_per_mstep": end_slope(steps, err) * 1e6,
        "alpha_end": float(m_last.get("adaptive/alpha", math.nan)),
        "w_local_end": float(m_last.get("hier/w_local", math.nan)),
        "run_dir": str(run_dir),
    }
    return row


# --------------------------------------------------------------------------------------------
# Collecting a study
# --------------------------------------------------------------------------------------------


def collect(study_dir: Path, trials, spec: dict) -> tuple[list[dict], list[dict]]:
    """(finished rows, unfinished trials with their progress) of the selected trials. Each
    row gets `samples_to_threshold`: the first env step where its evaluation-dataset pose
    error is <= the spec's ``threshold_m``."""
    done, pending = [], []
    key = eval_key(spec["eval_dataset"], "pose_error")
    for t in trials:
        run_dir = study_dir / "runs" / t.name
        path = run_dir / "done.json"
        if path.is_file():
            row = json.loads(path.read_text())
            steps, err = curve(read_jsonl(run_dir / "eval.jsonl"), key)
            row["samples_to_threshold"] = first_reach(steps, err, spec.get("threshold_m", 0.05))
            done.append(row)
            continue
        metrics = read_jsonl(run_dir / "metrics.jsonl")
        it = metrics[-1]["iteration"] if metrics else 0
        pending.append({"trial": t.name, "iteration": it, "iterations": t.iterations})
    return done, pending


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def _runs(rows, phase: str, config: str) -> list[dict]:
    return [r for r in rows if r["phase"] == phase and r["config"] == config]


def _seed_curves(rows: list[dict], key: str):
    """(common env steps, [n_seeds, n_points]) of `key` from each run's eval.jsonl, cut to the
    points every run has."""
    curves = [curve(read_jsonl(Path(r["run_dir"]) / "eval.jsonl"), key) for r in rows]
    curves = [c for c in curves if c[0].size]
    if not curves:
        return np.zeros(0), np.zeros((0, 0))
    n = min(c[0].size for c in curves)
    return curves[0][0][:n], np.stack([c[1][:n] for c in curves])


def _band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95 % half-width per column ([n_seeds, n_points]; half-width 0 for 1 seed)."""
    mean = values.mean(0)
    if values.shape[0] < 2:
        return mean, np.zeros_like(mean)
    half = np.array([mean_ci(values[:, j]).half_width for j in range(values.shape[1])])
    return mean, half


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _save(fig, ax, path: Path, ylabel: str, title: str, legend_size: int = 8) -> bool:
    """Log-scale pose-error axes against env steps (M), legend, saved to `path`."""
    ax.set_yscale("log")
    ax.set_xlabel("env steps (M)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return True


def _plot_seeds(ax, rows: list[dict], key: str, label: str, style: str = "-", alpha=0.15):
    """Mean over the runs' curves of `key` against env steps (M) with its 95 % band."""
    steps, vals = _seed_curves(rows, key)
    if not steps.size:
        return
    mean, half = _band(vals)
    line = ax.plot(steps / 1e6, mean, style, label=f"{label} (n={vals.shape[0]})")[0]
    ax.fill_between(steps / 1e6, mean - half, mean + half, alpha=alpha, color=line.get_color())


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_panels(rows, spec, ds: str, path: Path) -> bool:
    """Fig. 5: one panel per grid config, pose error on `ds` and on the own dataset against
    env steps, mean over seeds with a 95 % band."""
    configs = [c for c in spec["configs"] if _runs(rows, "grid", c)]
    if not configs:
        return False
    plt = _plt()
    cols = min(4, len(configs))
    nrows = math.ceil(len(configs) / cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(3.6 * cols, 2.9 * nrows), squeeze=False, sharey=True
    )
    for ax in axes.flat[len(configs) :]:
        ax.axis("off")
    for ax, name in zip(axes.flat, configs, strict=False):
        runs = _runs(rows, "grid", name)
        c = spec["configs"][name]
        for key, label, style in (
            (eval_key(ds, "pose_error"), ds, "-"),
            ("eval/pose_error", f"own ({c['dataset']})", "--"),
        ):
            _plot_seeds(ax, runs, key, label, style, alpha=0.2)
        ax.axhline(spec.get("threshold_m", 0.05), color="grey", lw=0.6, ls=":")
        ax.set_title(f"{name}: {c['algo']} on {c['dataset']} (n={len(runs)})", fontsize=9)
        ax.set_xlabel("env steps (M)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("pose error (m)")
    fig.suptitle(f"Pose error against env steps: mean over seeds, 95 % band ({ds} and own)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_all(rows, spec, ds: str, path: Path) -> bool:
    """Fig. 7: every grid config on one plot (pose error on `ds`)."""
    configs = [c for c in spec["configs"] if _runs(rows, "grid", c)]
    if not configs:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for name in configs:
        ls = "--" if spec["configs"][name]["dataset"] != "general" else "-"
        runs = _runs(rows, "grid", name)
        _plot_seeds(ax, runs, eval_key(ds, "pose_error"), name, ls, alpha=0.12)
    ax.axhline(spec.get("threshold_m", 0.05), color="grey", lw=0.6, ls=":")
    title = "All configs (solid: general, dashed: basic), mean and 95 % band"
    return _save(fig, ax, path, f"pose error on {ds} (m)", title)


def figure_pilot(rows, spec, ds: str, path: Path) -> bool:
    """The pilot's long baselines, with the grid's budget marked."""
    runs = [r for r in rows if r["phase"] == "pilot"]
    if not runs:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    budget = spec["iterations"] * steps_per_iteration(runs) / 1e6
    for r in runs:
        rows_ = read_jsonl(Path(r["run_dir"]) / "eval.jsonl")
        for key, style, label in (
            (eval_key(ds, "pose_error"), "-", ds),
            ("eval/pose_error", "--", f"own ({r['dataset']})"),
        ):
            s, v = curve(rows_, key)
            ax.plot(s / 1e6, v, style, label=f"{r['config']} s{r['seed']}: {label}")
    ax.axvline(budget, color="k", lw=0.8, ls=":", label="grid budget")
    title = "Pilot: each dataset's baseline at 3x the grid's budget (1 seed)"
    return _save(fig, ax, path, "pose error (m)", title, legend_size=7)


def figure_alpha(rows, spec, path: Path) -> bool:
    """Algorithm 1: alpha and both losses over training, per config with adaptive."""
    names = [
        c for c, v in spec["configs"].items() if v["algo"] == "adaptive" and _runs(rows, "grid", c)
    ]
    if not names:
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for name in names:
        for r in _runs(rows, "grid", name):
            m = read_jsonl(Path(r["run_dir"]) / "metrics.jsonl")
            it = np.array([x["iteration"] for x in m])
            for ax, key in zip(
                axes, ("adaptive/alpha", "adaptive/pose_loss", "adaptive/disc_loss"), strict=True
            ):
                v = np.array([x.get(key, math.nan) for x in m], np.float64)
                ax.plot(it, v, lw=0.8, label=f"{name} s{r['seed']}")
    for ax, title in zip(
        axes, ("alpha", "pose loss 1 - E[r^G]", "disc loss 1 - E[s(d)]"), strict=True
    ):
        ax.set_title(title)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_ablation(rows, spec, ds: str, path: Path) -> bool:
    """Each ablation beside its config's grid runs of the same seeds."""
    abl = spec.get("ablations") or {}
    pairs = [(k, a) for k, a in abl.items() if [r for r in rows if r["phase"] == k]]
    if not pairs:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for phase, a in pairs:
        arm = [r for r in rows if r["phase"] == phase]
        seeds = {r["seed"] for r in arm}
        ref = [r for r in _runs(rows, "grid", a["config"]) if r["seed"] in seeds]
        for label, group in ((a["config"], ref), (a.get("label", phase), arm)):
            _plot_seeds(ax, group, eval_key(ds, "pose_error"), label)
    return _save(fig, ax, path, f"pose error on {ds} (m)", "Ablations beside their grid runs")


# --------------------------------------------------------------------------------------------
# report.md
# --------------------------------------------------------------------------------------------


def _fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def steps_per_iteration(rows) -> float:
    """Env steps of one iteration, from the finished runs (NaN if none)."""
    per = [r["samples"] / r["iterations"] for r in rows if r["iterations"]]
    return float(per[0]) if per else math.nan


def results_table(rows, spec) -> list[str]:
    ref = spec.get("reference") or next(iter(spec["configs"]))
    ds_ref = spec.get("dataset_reference") or {}
    ds = spec["eval_dataset"]
    lines = [
        f"| config | algo | dataset | runs | {ds} pose error (m) | own-dataset pose error (m) "
        f"| success ({ds}) | vs {ref}: diff (m), p | vs same-dataset baseline: diff (m), p "
        "| samples to first reach (M) | wall per run (min) |",
        "|---|---|---|---:|---|---|---|---|---|---|---:|",
    ]
    base = [r["eval_pose_error_final"] for r in _runs(rows, "grid", ref)]
    for name, c in spec["configs"].items():
        runs = _runs(rows, "grid", name)
        if not runs:
            lines.append(f"| {name} | {c['algo']} | {c['dataset']} | 0 | not run yet | | | | | | |")
            continue
        e = [r["eval_pose_error_final"] for r in runs]
        own = mean_ci([r["own_pose_error_final"] for r in runs])
        succ = mean_ci([r["eval_success_rate"] for r in runs])
        vs = welch(e, base) if name != ref else None
        same = ds_ref.get(c["dataset"])
        same_base = [r["eval_pose_error_final"] for r in _runs(rows, "grid", same)] if same else []
        vs_same = welch(e, same_base) if same and same != name else None
        reach = [r["samples_to_threshold"] for r in runs]
        reached = [x for x in reach if not math.isnan(x)]
        reach_txt = (
            f"{mean_ci(np.array(reached) / 1e6).format(2)}, {len(reached)}/{len(runs)} reached"
            if reached
            else f"never ({len(runs)} runs)"
        )
        wall = np.mean([r["wall_s"] for r in runs]) / 60
        lines.append(
            f"| {name} | {c['algo']} | {c['dataset']} | {len(runs)} | {mean_ci(e).format(4)} "
            f"| {own.format(4)} | {succ.format(2)} "
            f"| {(vs.format_diff(4) + ', p = ' + vs.format_p()) if vs else '(reference)'} "
            f"| {(vs_same.format_diff(4) + ', p = ' + vs_same.format_p()) if vs_same else '—'} "
            f"| {reach_txt} | {wall:.1f} |"
        )
    return lines


def per_run_table(rows) -> list[str]:
    lines = [
        "| run | samples | wall (min) | walk_eval final / best (m) | own final / best (m) "
        "| success walk_eval / own | slope at end (m per M steps) | alpha / w_local at end |",
        "|---|---:|---:|---|---|---|---:|---|",
    ]
    for r in rows:
        name = f"{r['phase']}/{r['config']} s{r['seed']}"
        extra = _fmt(r["alpha_end"]) if not math.isnan(r["alpha_end"]) else _fmt(r["w_local_end"])
        lines.append(
            f"| {name} | {r['samples']:,} | {r['wall_s'] / 60:.1f} "
            f"| {_fmt(r['eval_pose_error_final'], 4)} / {_fmt(r['eval_pose_error_best'], 4)} "
            f"| {_fmt(r['own_pose_error_final'], 4)} / {_fmt(r['own_pose_error_best'], 4)} "
            f"| {_fmt(r['eval_success_rate'], 2)} / {_fmt(r['own_success_rate'], 2)} "
            f"| {_fmt(r['eval_slope_per_mstep'], 4)} | {extra} |"
        )
    return lines


def per_clip_table(rows, spec, ds: str, configs: list[str], phase: str = "grid") -> list[str]:
    """Final pose error per clip of `ds` (evaluate.py's per-clip rows of each run's last
    checkpoint), mean over the seeds of each config of `phase`; '' where no run has it."""
    table: dict[str, dict[str, list[float]]] = {}
    shown = []
    for name in configs:
        for r in _runs(rows, phase, name):
            path = Path(r["run_dir"]) / "final_eval" / ds / "eval_report.json"
            if not path.is_file():
                continue
            if name not in shown:
                shown.append(name)
            for row in json.loads(path.read_text())["per_clip"]:
                table.setdefault(row["clip"], {}).setdefault(name, []).append(row["pose_error"])
    if not table:
        return []
    lines = [
        "| clip | " + " | ".join(shown) + " |",
        "|---|" + "---:|" * len(shown),
    ]
    for clip, by in table.items():
        cells = [f"{np.mean(by[c]):.4f}" if c in by else "" for c in shown]
        lines.append(f"| {clip} | " + " | ".join(cells) + " |")
    return lines


def pilot_lines(rows, spec, ds: str) -> list[str]:
    """Where each pilot curve is at the grid's budget: value and slope there and at its end."""
    out = []
    for r in [r for r in rows if r["phase"] == "pilot"]:
        budget = spec["iterations"] * r["samples"] / r["iterations"]
        s, v = curve(read_jsonl(Path(r["run_dir"]) / "eval.jsonl"), eval_key(ds, "pose_error"))
        if not s.size:
            continue
        at = v[np.searchsorted(s, budget, side="right") - 1] if s[0] <= budget else math.nan
        keep = s <= budget
        slope_budget = end_slope(s[keep], v[keep]) * 1e6
        slope_end = end_slope(s, v) * 1e6
        out.append(
            f"- {r['config']} ({r['dataset']}, seed {r['seed']}): {ds} pose error "
            f"{_fmt(float(v[0]), 3)} m at the start, {_fmt(float(at), 4)} m at the grid's budget "
            f"({budget / 1e6:.2f} M steps; slope over the last quarter up to there "
            f"{_fmt(slope_budget, 4)} m per M steps), {_fmt(float(v[-1]), 4)} m at "
            f"{s[-1] / 1e6:.2f} M (slope {_fmt(slope_end, 4)} m per M steps), best "
            f"{_fmt(float(v.min()), 4)} m."
        )
    return out


def ablation_lines(rows, spec) -> list[str]:
    out = []
    for phase, a in (spec.get("ablations") or {}).items():
        arm = [r for r in rows if r["phase"] == phase]
        if not arm:
            out.append(f"- {phase}: not run yet.")
            continue
        seeds = {r["seed"] for r in arm}
        ref = [r for r in _runs(rows, "grid", a["config"]) if r["seed"] in seeds]
        x = [r["eval_pose_error_final"] for r in arm]
        y = [r["eval_pose_error_final"] for r in ref]
        w = welch(x, y)
        succ_arm = mean_ci([r["eval_success_rate"] for r in arm]).format(2)
        succ_ref = mean_ci([r["eval_success_rate"] for r in ref]).format(2)
        out.append(
            f"- {a.get('label', phase)}: walk_eval pose error {mean_ci(x).format(4)} m against "
            f"{mean_ci(y).format(4)} m with it (same seeds); difference {w.format_diff(4)} m, "
            f"p = {w.format_p()}; success {succ_arm} against {succ_ref}."
        )
    return out


def write_report(study_dir: Path, spec: dict, trials) -> Path:
    """results.csv, the figures and report.md of the study in `study_dir`."""
    rows, pending = collect(study_dir, trials, spec)
    write_csv(rows, study_dir / "results.csv")
    ds = spec["eval_dataset"]
    figs = {
        "fig5.png": figure_panels(rows, spec, ds, study_dir / "fig5.png"),
        "fig7.png": figure_all(rows, spec, ds, study_dir / "fig7.png"),
        "pilot.png": figure_pilot(rows, spec, ds, study_dir / "pilot.png"),
        "alpha.png": figure_alpha(rows, spec, study_dir / "alpha.png"),
        "ablation.png": figure_ablation(rows, spec, ds, study_dir / "ablation.png"),
    }
    n_grid = sum(1 for t in trials if t.phase == "grid")
    d_grid = sum(1 for r in rows if r["phase"] == "grid")
    per_it = steps_per_iteration(rows)
    steps = "" if math.isnan(per_it) else f" = {spec['iterations'] * per_it:,.0f} env steps"
    lines = [
        f"# Study `{spec['name']}`",
        "",
        f"{len(rows)} of {len(trials)} runs finished ({d_grid} of {n_grid} grid runs). Budget: "
        f"{spec['iterations']} iterations{steps} per grid run; seeds {spec['seeds']}; "
        f"evaluation on `{ds}` and on each run's own dataset; means over seeds with 95 % "
        "Student-t intervals; tests: Welch's t-test.",
        "",
    ]
    started = [p for p in pending if p["iteration"] > 0]
    if started:
        lines += ["In progress (iterations done / budget):", ""]
        lines += [f"- {p['trial']}: {p['iteration']} / {p['iterations']}" for p in started]
        lines.append("")
    waiting = [p["trial"] for p in pending if p["iteration"] == 0]
    if waiting:
        lines += [f"Not started: {len(waiting)} ({', '.join(waiting)}).", ""]
    lines += ["## Final pose error, by config (grid)", "", *results_table(rows, spec), ""]
    lines += [f"## Final pose error per clip of `{ds}` (m, mean over seeds)", ""]
    lines += per_clip_table(rows, spec, ds, list(spec["configs"])) or ["No final evaluation yet."]
    lines.append("")
    for dataset in dict.fromkeys(c["dataset"] for c in spec["configs"].values()):
        names = [n for n, c in spec["configs"].items() if c["dataset"] == dataset]
        table = per_clip_table(rows, spec, dataset, names)
        if table and dataset != ds:
            lines += [f"## Final pose error per clip of `{dataset}` (m, mean over seeds)", ""]
            lines += [*table, ""]
    factor = (spec.get("pilot") or {}).get("budget_factor", 3)
    pilot = pilot_lines(rows, spec, ds) or ["No pilot run has finished."]
    lines += [f"## Pilot: the baselines at {factor}x the budget", "", *pilot, ""]
    pilot_configs = list((spec.get("pilot") or {}).get("configs", []))
    table = per_clip_table(rows, spec, ds, pilot_configs, phase="pilot")
    if table:
        lines += [f"Final pose error per clip of `{ds}` at {factor}x the budget (m):", ""]
        lines += [*table, ""]
    lines += ["## Ablations", "", *(ablation_lines(rows, spec) or ["None in this study."]), ""]
    lines += ["## Every run", "", *per_run_table(rows), ""]
    lines += ["## Figures", ""]
    lines += [f"![{k}]({k})" for k, ok in figs.items() if ok]
    path = study_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


BEGIN = "<!-- study-report:begin -->"
END = "<!-- study-report:end -->"


def publish(study_dir: Path, docs: Path) -> None:
    """Copy results.csv to docs/study_results.csv, the figures to docs/img/study_<name> and the
    report into docs/study.md between BEGIN and END (the hand-written text around them is
    kept)."""
    img = docs / "img"
    img.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(study_dir / "results.csv", docs / "study_results.csv")
    body = (study_dir / "report.md").read_text()
    for fig in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", body):
        shutil.copyfile(study_dir / fig, img / f"study_{fig}")
        body = body.replace(f"]({fig})", f"](img/study_{fig})")
    body = "\n".join(line for line in body.splitlines() if not line.startswith("# Study"))
    target = docs / "study.md"
    text = target.read_text() if target.is_file() else f"# The study\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text or END not in text:
        raise ValueError(f"{target}: no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    target.write_text(f"{head}{BEGIN}\n{body.strip()}\n{END}{tail}")
