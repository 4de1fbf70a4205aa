# @package _global_
# Paper Table II: zero-shot classification of APC 2016 object crops into its 39 classes with CLIP,
# top-1 and top-5, by prompt set — one row per prompt set:
#   CLIP   prompts=template          product names as written, "A picture of a crayola_24_ct"
#                                    ("the exact same wording as the original product name")
#   CLIP+  prompts=apc_descriptions  one short description per object, "A picture of a box of crayons"
#   CLIP++ prompts=apc_ensemble      the four formats "A picture of a {}", "A picture of a {}, a product",
#                                    "A {}, a product", "{}" x 5 short descriptions = 20 prompts per class
# All three rows, then the table beside the paper's:
#   objm classify -m experiment=table2_prompts dataset.root=DIR
#   objm report outputs/classify-multirun/DATE
# or one row: objm classify experiment=table2_prompts dataset.root=DIR prompts=apc_ensemble
# The paper's CLIP is ViT-B/32 with OpenAI's weights (the clip_* defaults). The descriptions are
# objm_datasets/apc_descriptions.yaml (hand-written from the products' public descriptions; the
# paper's tuned wording is not published). Scores: top-1 and top-5 accuracy over all 39 labels
# (the paper's random guess: 2.6 / 12.8).
#
# The paper's choices are set explicitly (FIDELITY in README.md): name cleaning here, the crop
# geometry below; each row's templates and descriptions are in its own conf/prompts/<row>.yaml
# (a preset key must exist in every prompt set of the sweep). tests/unit/test_fidelity_data.py pins the
# composed rows, so a changed default cannot change them silently.
defaults:
  - override /dataset: apc

# All of the data (apc yields min(n_problems, candidate pairs)); classify decides how it walks the crops.
n_problems: 1000000000
dataset:
  mask_pattern: segm/frame-{frame:06d}.segm.png  # the ground-truth segmentation (pixel = 6 x object id)
  threshold_pattern: null  # (per-object predicted masks only)
  min_area: 200  # an object is in a frame with >= 200 mask pixels (the toolbox's evaluation rule)
  padding: 0.1  # crop: the mask's box + 10 % of its longer side (paper silent; objm's choice)
  background: keep  # the crop keeps the pixels around the object
  square: false  # crop geometry: the box as is, then the model's resize + centre crop (paper silent)
prompts:
  # CLIP: the product names exactly as written (no underscore cleaning). CLIP+ and CLIP++ use
  # descriptions only (apc_descriptions: missing=error; apc_ensemble: include_label=false), so the
  # name is never in their prompts.
  clean_labels: false
fidelity:
  precision: fp32  # (paper silent; objm's choice) float32 features on every device: exact, device-independent numbers

hydra:
  sweeper:
    params:
      prompts: template,apc_descriptions,apc_ensemble
