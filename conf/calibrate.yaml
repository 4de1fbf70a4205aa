# objm calibrate: fit a matcher's "no match" — the score normalisation, temperature and threshold of the
# assigner that maximise F1 on unbalanced problems — and measure it on held-out problems.
#   objm calibrate matcher=colour_hist dataset.distractors=2 dataset.missing=1 --out cal.yaml
#   objm run matcher=colour_hist dataset.distractors=2 dataset.missing=1 assigner.calibration=cal.yaml seed=7
# The fit set is the dataset's first n_problems problems of `seed`; the held-out set its problems of
# `calibrate.heldout_seed` (problems with the same crops as a fit problem are dropped from it).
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

calibrate:
  out: null  # the calibration file to write (--out FILE is an alias); null = calibration.yaml in the run directory
  heldout_seed: null  # the seed of the held-out problems; null = seed + 1
  heldout_problems: null  # how many held-out problems; null = n_problems
  normalise: [none, zscore, softmax]  # the normalisations tried (assigner.normalise); one, or a list
  temperatures: [0.05, 0.1, 0.2, 0.5, 1.0, 2.0]  # the softmax temperatures tried
  n_thresholds: 64  # the most candidate thresholds per setting (midpoints between the scores of the pairs made without one)
