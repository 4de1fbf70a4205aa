# @package _global_
# Paper Table I, LVIS columns: cross-instance matching on LVIS v1, 20,000 problems of N = 8 and
# N = 20 labels (two different crops per label, from ground-truth masks; prompts "A picture of a {}").
#   objm data fetch lvis --root DIR
#   objm run -m experiment=table1_lvis dataset.root=DIR
# sweeps the paper's seven matchers (CLIP-SemFeat as -N) over n_way=8,20 (hydra.sweeper.params
# below); name them on the command line to run fewer, e.g.
#   objm run -m experiment=table1_lvis dataset.root=DIR matcher=random,colour_hist,alexnet_s,resnet50_s,resnet50_g,clip_visual,clip_semfeat n_way=8,20
# CLIP-SemFeat-K (all 40 labels as prompts) is a second sweep, reported together with the first:
#   objm run -m experiment=table1_lvis dataset.root=DIR matcher=clip_semfeat matcher.labels=all n_way=8,20
# On a cluster, split each benchmark into shards (objm report merges them exactly):
#   … hydra/launcher=slurm shard=0/4,1/4,2/4,3/4
#   objm report outputs/run-multirun/DATE
#
# The paper's choices are set here explicitly (FIDELITY in README.md), so that a changed default can
# never change this preset silently: prompt and assigner keys below, and the matchers' own choices
# through the `fidelity` block that conf/matcher/*.yaml read. tests/unit/test_fidelity_data.py pins it.
defaults:
  - override /dataset: lvis
  - override /assigner: hungarian  # one-to-one assignment from S (targets x sources)
  - override /prompts: template  # the paper's LVIS prompts: "A picture of a {}"

n_problems: 20000
n_way: 8
# The LVIS rules and crop geometry (min_area 1024 = 32^2, padding 0.1, background keep, square false)
# are conf/dataset/lvis.yaml's defaults, pinned by tests/unit/test_fidelity_data.py: no dataset keys here,
# so that the sweep also runs on another dataset (dataset=… on the command line).
prompts:
  clean_labels: true  # LVIS names as words: "bow_(weapon)" -> "bow" (paper silent; objm's choice)

fidelity:  # the matchers' paper choices, pinned for every matcher of the sweep (base.yaml)
  clip_discrete_rule: paper  # "takes same-labelled crops as matched"
  semfeat_present: both  # "the objects known to be present in both scenes"
  colour_hist_pixels: crop  # histograms over "all pixels in an image"
  precision: fp32  # (paper silent; objm's choice) float32 features on every device: exact, device-independent numbers

hydra:
  sweeper:
    params:
      matcher: random,colour_hist,alexnet_s,resnet50_s,resnet50_g,clip_visual,clip_semfeat
      n_way: 8,20
