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

# A folder of crops, one sub-folder per class (DIR/<label>/<name>.png; a <name>.mask.png beside it,
# or an alpha channel, marks the object, else the whole image is), tuned on instead of the dataset's
# crops, as `objm classify crops=DIR` reads it (`objm data crops` writes one from a dataset);
# null = the unique labelled crops of the dataset's first n_problems problems. `--crops DIR` is an alias.
crops: null
