defaults:
  - _self_
  - /_model_options/matcher@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background, cache: conf/_model_options/matcher.yaml

_name_: resnet50_g
pretrained: IMAGENET1K_V1  # torchvision ImageNet weights tag (V1: what pretrained=True gave in the paper's time)
