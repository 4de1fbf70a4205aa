# @package _global_
# Paper Table I, APC columns: same-instance matching on the MIT-Princeton APC 2016 "shelf & tote"
# data in its four settings — easy (same scene, close views), medium (same scene, diagonally
# opposite views), hard (different scenes, same setting), hardest (shelf vs tote) — each over
# every candidate pair of its setting (pairs where both scenes hold one object are removed).
#   objm data fetch apc --root DIR
#   objm run -m experiment=table1_apc dataset.root=DIR
# sweeps the paper's seven matchers (CLIP-SemFeat as -N) over the four difficulties
# (hydra.sweeper.params below); to run fewer, name them on the command line, e.g.
#   objm run -m experiment=table1_apc dataset.root=DIR matcher=colour_hist,clip_semfeat dataset.difficulty=easy,hardest
# CLIP-SemFeat-K (all 39 labels as prompts) is a second sweep, reported with the first:
#   objm run -m experiment=table1_apc dataset.root=DIR matcher=clip_semfeat matcher.labels=all
#   objm report outputs/run-multirun/DATE1 outputs/run-multirun/DATE2
#
# The paper's choices are set here explicitly (FIDELITY in README.md), so that a changed default can
# never change this preset silently: the dataset, crop, prompt and assigner keys below, and the
# matchers' own choices through the `fidelity` block that conf/matcher/*.yaml read (a matcher key
# itself cannot be set here: it would fail for the other matchers of a `-m matcher=...` sweep).
# tests/unit/test_fidelity_data.py and tests/integration/test_fidelity_matchers.py pin the composed preset.
defaults:
  - override /dataset: apc
  - override /assigner: hungarian  # one-to-one assignment from S (targets x sources)
  - override /prompts: template  # CLIP-SemFeat's label prompts: "A picture of a {}" with each product name

# All pairs: the apc dataset yields min(n_problems, number of candidate pairs) problems.
n_problems: 1000000000
dataset:
  mask_pattern: segm/frame-{frame:06d}.segm.png  # the ground-truth segmentation (pixel = 6 x object id)
  threshold_pattern: null  # (per-object predicted masks only)
  min_area: 200  # an object is in a frame with >= 200 mask pixels (the toolbox's evaluation rule)
  padding: 0.1  # crop: the mask's box + 10 % of its longer side (paper silent; objm's choice)
  background: keep  # the crop keeps the pixels around the object (the whole crop is the image)
  square: false  # crop geometry: the box as is, then the model's resize + centre crop (paper silent)
prompts:
  clean_labels: false  # the product names as written, "crayola_24_ct" (Table II: "exact same wording")

fidelity:  # the matchers' paper choices, pinned for every matcher of the sweep (base.yaml)
  clip_discrete_rule: paper  # "takes same-labelled crops as matched"
  semfeat_present: both  # "the objects known to be present in both scenes"
  colour_hist_pixels: crop  # histograms over "all pixels in an image"
  precision: fp32  # (paper silent; objm's choice) float32 features on every device: exact, device-independent numbers

hydra:
  sweeper:
    params:
      matcher: random,colour_hist,alexnet_s,resnet50_s,resnet50_g,clip_visual,clip_semfeat
      dataset.difficulty: easy,medium,hard,hardest
