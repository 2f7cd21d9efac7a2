# The study of py_client/study.py: baseline AMP, Algorithm 1 and Algorithm 2 on a general and a
# basic dataset (the paper's Fig. 5 and Fig. 7), 3 seeds each, plus the grid's missing cell,
# the repaired Algorithm 1, a 3x-budget pilot of each dataset's baseline and the residual-action
# ablation. Everything here was fixed before any run of the study was looked at
# (docs/study.md says when and why anything changed afterwards).
#
# Budget: `iterations` PPO iterations of 4096 transitions (configs/default.yaml: 128 envs x 32
# steps), the same for every run; env steps = iterations x 4096. Sized so that the grid (21
# runs) fits in about 8 hours of the 2-core development machine (docs/study.md: measured
# seconds per iteration on each dataset, evaluations included).
#
# Trials run in this order: pilot, grid (seed by seed, so that a partial study covers every
# config), then the ablations. Format: py_client/study.py.
name: amp_study
seeds: [0, 1, 2]
iterations: 1000         # 4.10 M env steps per grid run (pilot: 3000, 12.3 M)
# Evaluation: every run is measured on `eval_dataset` (the walking clips both datasets
# contain) and on its own training dataset, every `eval_every` iterations and at the end,
# with episodes that tile each clip (py_client/evaluate.py).
eval_dataset: walk_eval
threshold_m: 0.05          # "samples to first reach" this walk_eval pose error
# --set overrides of train.py given to every run (the rest is configs/default.yaml).
common:
  # The study ran before collect.overlap and disc.grad_penalty_samples became defaults
  # (2026-12-24): its runs keep the plain loop and the whole-minibatch penalty.
  collect.overlap: false
  disc.grad_penalty_samples: 0
  eval_every: 20
  checkpoint_every: 20
  keep_checkpoints: 2
  progress: false
configs:
  baseline:       {algo: amp,      dataset: general, paper: "Fig. 5a"}
  alg1:           {algo: adaptive, dataset: general, paper: "Fig. 5b"}
  alg2:           {algo: hier,     dataset: general, paper: "Fig. 5c"}
  alg1_basic:     {algo: adaptive, dataset: basic,   paper: "Fig. 5d"}
  alg2_basic:     {algo: hier,     dataset: basic,   paper: "Fig. 6"}
  baseline_basic: {algo: amp,      dataset: basic,   paper: "not in the paper (completes the 2x3 grid)"}
  alg1_fixed:
    algo: adaptive
    dataset: general
    paper: "not in the paper (Algorithm 1 with the scale-free rule)"
    set: {adaptive.rule: normalized}
# The comparison baseline of the report's tests, and per dataset the same-dataset baseline.
reference: baseline
dataset_reference: {general: baseline, basic: baseline_basic}
# One baseline per dataset at budget_factor x the grid's budget, one seed, run first: where is
# each curve at the grid's budget (still falling or flat)?
pilot:
  configs: [baseline, baseline_basic]
  seeds: [0]
  budget_factor: 3
# Extra arms: a config with overrides, compared with that config's grid runs of the same seeds.
ablations:
  residual_off:
    config: baseline_basic
    seeds: [0, 1]
    set: {ppo.residual_actions: false}
    label: "baseline_basic without residual actions"
