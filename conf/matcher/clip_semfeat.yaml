defaults:
  - _self_
  - /_model_options/matcher@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background, cache: conf/_model_options/matcher.yaml

_name_: clip_semfeat
model: ViT-B-32  # open_clip architecture, hf-hub:org/repo or local-dir:/path
pretrained: openai  # open_clip pretrained tag (the paper's CLIP); ignored for hf-hub:/local-dir:
labels: present  # present: ground-truth labels of the objects present (-N, see present); all: the dataset's K labels (-K)
present: ${oc.select:fidelity.semfeat_present,both}  # (default both, set in base.yaml's fidelity block) with labels=present: both = labels of the objects present in both scenes (a target's label only if a source has it; the paper's Table I experiment); target = every target object's label (the paper's method section)
prompts: ${oc.select:prompts,null}  # the prompt set (prompts=<name>); null = "A picture of a {}"
normalise_semantic: false  # true: L2-normalise each semantic-feature row first (an ablation, not the paper's)
