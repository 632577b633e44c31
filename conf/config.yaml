# GraspSense: the composed configuration. Groups mirror stages/ (see README "Configuration").
defaults:
  - object: paper_cup        # built-in default object; its own default material comes with it
  - action: pick_up
  - mode: default
  - hand: shadow
  - parser: rules
  - perceive: default
  - symmetry: default
  - asset: default
  - forcemap: default
  - candidates: default
  - select: default
  - grip: default
  - _self_

command: null        # natural-language command; resolved into (object, action, mode) before stages
until: null          # stop after this stage (perceive|asset|forcemap|candidates|select|grip)
dry_run: false       # print, per stage, whether it would be reused or recomputed; run nothing
debug: false         # show full tracebacks for errors
progress: true       # progress bars in long stages (candidates' optimisation); not in any cache key

artifacts:
  root: artifacts    # artifact store root (relative to the directory run.py is started from)

# Filled in by the task resolution before any stage runs (never set by hand).
task: {}

hydra:
  callbacks:
    sweep_failures:              # a multirun's summary table + its failed jobs, non-zero exit
      _target_: stages.multirun.SweepFailures
  job:
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${gs_uid:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}-${gs_uid:}
    subdir: ${hydra.job.num}
