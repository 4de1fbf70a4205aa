defaults:
  - _self_
  - /_model_options/extractor@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background: conf/_model_options/extractor.yaml

_name_: clip
model: ViT-B-32  # open_clip architecture, hf-hub:org/repo or local-dir:/path
pretrained: openai  # open_clip pretrained tag; ignored for hf-hub:/local-dir:
