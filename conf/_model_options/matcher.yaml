# Settings every model-backed matcher shares: the model-backed extractor's (extractor.yaml beside this
# file) and the embedding cache. conf/matcher/{alexnet_s,clip_discrete,clip_semfeat,clip_visual,resnet50_g,
# resnet50_s,visual}.yaml pull them in after their own keys. An option file does not set these keys itself
# (this file would win): change one on the command line (matcher.batch_size=16) or in an experiment preset.
defaults:
  - extractor@_here_
  - _self_

cache: true  # embed each unique crop once, through the on-disk embedding cache
cache_dtype: float32  # the cache's storage precision: float32, or float16 (half the disk; the assignments of every built-in matcher on sim are unchanged)
