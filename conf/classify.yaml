# objm classify: zero-shot classification of a dataset's object crops by a prompt set
# (the paper's Table II, for any dataset): top-1 / top-5 accuracy beside random guessing.
#   objm classify dataset=sim prompts=ensemble
#   objm classify dataset=apc dataset.root=DIR prompts=apc_descriptions
#   objm classify -m prompts=template,ensemble,file prompts.path=tuned.yaml   (one run per prompt set)
# The CLIP model and its options are the matcher's (matcher.model=…, matcher.allow_random_weights=true);
# the prompt set is the `prompts` group, as for objm run.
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
  - override hydra/job_logging: objm

# A folder of crops, one sub-folder per class (DIR/<label>/<name>.png; a <name>.mask.png beside it,
# or an alpha channel, marks the object, else the whole image is), classified instead of the
# dataset's crops; null = the unique labelled crops of the dataset's first n_problems problems.
crops: null
