defaults:
  - _self_
  - /_model_options/matcher@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background, cache: conf/_model_options/matcher.yaml

_name_: clip_visual
model: ViT-B-32  # open_clip architecture, hf-hub:org/repo or local-dir:/path
pretrained: openai  # open_clip pretrained tag (the paper's CLIP); ignored for hf-hub:/local-dir:
