# @package _global_
# The paper's robot protocol (Table III), in simulation: 20 goal scenes of 2-10 objects,
# 3 rearrangements of each (60 episodes), same- and cross-instance. Sweep the matchers:
#   objm rearrange -m experiment=table3_sim matcher=random,colour_hist,clip_semfeat,clip_discrete
# Each job prints its matching accuracy beside the paper's and its rearrangement success;
# the sweep ends with Table III, one row per matcher. The current scenes keep the paper's
# "occasional occlusion, no dense clutter" through scene.occlusion (rearrange.yaml's default).
#
# The paper's choices are set explicitly (FIDELITY in README.md): prompt, crop and assigner keys below
# (only keys every option of their group has: the segmenters all crop with padding/background), and
# the matchers' own choices through the `fidelity` block that conf/matcher/*.yaml read.
defaults:
  - override /assigner: hungarian  # one-to-one assignment from S (targets x sources)
  - override /prompts: template  # "A picture of a {}" with each object's name
prompts:
  clean_labels: true  # catalogue names as words (paper silent; objm's choice)
segmenter:
  padding: 0.1  # crop: the mask's box + 10 % of its longer side (paper silent; objm's choice)
  background: keep  # the crop keeps the pixels around the object
scene:
  n_objects: [2, 10]
  rearrangements_per_goal: 3
episodes: 60
fidelity:  # the matchers' paper choices, pinned for every matcher of the sweep (base.yaml)
  clip_discrete_rule: paper  # "takes same-labelled crops as matched"
  semfeat_present: both  # "the objects known to be present in both scenes"
  colour_hist_pixels: crop  # histograms over "all pixels in an image"
  precision: fp32  # (paper silent; objm's choice) float32 features on every device: exact, device-independent numbers

hydra:
  sweeper:
    params:
      # Both settings of Table III in one sweep (add matchers on the command line).
      scene.setting: same_instance,cross_instance
