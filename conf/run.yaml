# objm run: benchmark a matcher on a dataset and score it with the paper's accuracy.
#   objm run matcher=clip_semfeat dataset=sim n_way=8
defaults:
  - base
  - paths: default
  - dataset: sim
  - matcher: clip_semfeat
  - assigner: hungarian
  - prompts: template
  - optional experiment: null
  - _self_
  # Machine-local settings (README "Local settings"), last so they win over the rest; absent: nothing.
  - optional local: default
  - override hydra/job_logging: objm
