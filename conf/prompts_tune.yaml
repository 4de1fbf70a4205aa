# objm prompts tune: choose each class's text descriptions from a few reference crops, measured on
# held-out crops. The tuning options are command-line options (objm prompts tune --help); this config
# selects the crops (dataset), the CLIP model (matcher) and the prompt set to start from (prompts):
#   objm prompts tune dataset=apc dataset.root=DIR --candidates pkg://objm_datasets/apc_descriptions.yaml
defaults:
  - base
  - paths: default
  - dataset: sim
  - matcher: clip_semfeat
  - prompts: template
  - optional experiment: null
  - _self_
  # Machine-local settings (README "Local settings"), last so they win over the rest; absent: nothing.
  - optional local: default
