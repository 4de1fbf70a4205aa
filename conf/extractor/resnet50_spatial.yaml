defaults:
  - _self_
  - /_model_options/extractor@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background: conf/_model_options/extractor.yaml

_name_: resnet50_spatial
pretrained: IMAGENET1K_V1  # torchvision ImageNet weights tag
