defaults:
  - _self_
  - /_model_options/matcher@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background, cache: conf/_model_options/matcher.yaml

_name_: visual
extractor:  # any objm.extractors plugin: a name (matcher.extractor=clip, its defaults) or _name_ plus settings
  _name_: timm  # the extractor plugin
  model: vit_small_patch14_dinov2.lvd142m  # a timm model with its pretrained tag
