defaults:
  - _self_
  - /_model_options/extractor@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background: conf/_model_options/extractor.yaml

_name_: timm
model: vit_small_patch14_dinov2.lvd142m  # a timm model with its pretrained tag, or hf-hub:org/repo
