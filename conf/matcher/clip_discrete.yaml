defaults:
  - _self_
  - /_model_options/matcher@_here_  # weights, allow_random_weights, device, batch_size, num_workers, precision, background, cache: conf/_model_options/matcher.yaml

_name_: clip_discrete
model: ViT-B-32  # open_clip architecture, hf-hub:org/repo or local-dir:/path
pretrained: openai  # open_clip pretrained tag (the paper's CLIP); ignored for hf-hub:/local-dir:
labels: present  # present: ground-truth labels of the objects present (-N, see present); all: the dataset's K labels (-K); no oracle: vocabulary (every label of the open vocabulary) or auto (per problem, the auto_top vocabulary labels its own crops score highest)
present: ${oc.select:fidelity.semfeat_present,both}  # (default both, set in base.yaml's fidelity block) with labels=present: both = labels of the objects present in both scenes (a target's label only if a source has it; the paper's Table I experiment); target = every target object's label (the paper's method section)
vocabulary: null  # with labels=vocabulary|auto: a vocabulary file (YAML list of names or {name, synonyms}; or text, one "name, synonym, ..." per line); null = objm's own: LVIS v1's 1,203 categories, then the sim and APC classes (1,248 labels)
auto_top: 16  # with labels=auto: labels kept per problem (m): each crop's auto_per_crop best vocabulary labels are pooled, each scored by the best score a crop that chose it gave it
auto_per_crop: 3  # with labels=auto: labels each crop, target or source, adds to the pool (k)
rule: ${oc.select:fidelity.clip_discrete_rule,paper}  # (default paper, set in base.yaml's fidelity block) paper: same predicted label = match (the paper; the matcher assigns, of several same-label sources the one CLIP scores highest for the label, none -> unmatched; the assigner is not used); hungarian: the configured assigner decides from S (1 + tie-break for the same label), objm's variant before issue 12
prompts: ${oc.select:prompts,null}  # the prompt set (prompts=<name>); null = "A picture of a {}"
normalise_semantic: false  # true: L2-normalise each semantic-feature row first (an ablation, not the paper's)
