# Default training config of py_client/train.py (every field: `python py_client/train.py
# --help` or the table in py_client/README.md). Values here override the dataclass defaults
# of py_client/config.py; command-line flags and --set override these.
#
# Sized for a 2-core CPU machine: 128 envs x 32 steps = 4096 transitions per iteration,
# [256, 256] MLPs, Adam, gamma 0.95 (dense pose-tracking reward), fixed action std 0.1.
algo: hier
seed: 0
iterations: 300
time_budget_s: 0.0
eval_every: 25
eval_envs: 16
eval_steps: 150
eval_datasets: []            # more datasets evaluated beside the training one (eval/<name>/...)
checkpoint_every: 25
keep_checkpoints: 3
torch_threads: 1

env:
  dataset: ""                 # "" = the server's default clip
  num_envs: 128
  # control_hz, substeps and episode_length are not set here: the server's defaults apply
  # (the run's session_config.json has the values in force).
  enable_termination: true
  rsi_start_at_zero_prob: 0.1
  tracking_termination_m: 0.5 # also end an episode when a body is 0.5 m off its reference
  clip_reweight: 0.5          # failure-weighted episode starts on datasets of several clips
  reference_frames_in_obs: 1  # the policy sees the next reference frame (tracking target)
  reward: {}                  # {} = the server's weights and scales (session_config.json)

collect:
  pipeline: false             # true: env groups, one stepped while the learner acts for another
  groups: 2
  overlap: true               # the next rollout collected during this update (false: in turn)

ppo:
  steps_per_iter: 32
  epochs: 4
  minibatches: 4
  gamma: 0.95
  lam: 0.95
  clip: 0.2
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  lr_schedule: constant
  max_grad_norm: 1.0
  bound_coef: 10.0
  action_std: 0.1
  learn_std: false
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]

disc:
  loss: lsgan
  hidden: [256, 128]
  lr: 1.0e-4
  epochs: 1
  minibatch_size: 1024
  grad_penalty: 10.0
  grad_penalty_samples: 256 # reference rows per step the penalty averages over (0: all)
  logit_reg: 0.05
  weight_decay: 1.0e-4
  replay_size: 32768
  replay_fraction: 0.5
  task_weight: 0.5
  style_weight: 0.5

adaptive:
  rule: relative              # the paper's; normalized = the scale-free repair (docs/study.md)
  gain: 2.0
  alpha_init: 0.5
  alpha_step: 0.05
  alpha_min: 0.1
  alpha_max: 0.9
  loss_ema: 0.9

hier:                         # window: the server's default (see session_config.json)
  global_hidden: [256, 128]
  weight_lr: 0.01
  weight_temperature: 0.2
  w_local_init: 0.5
