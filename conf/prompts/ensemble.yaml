_name_: ensemble  # templates × descriptions per label, averaged (the paper's CLIP++; on APC: prompts=apc_ensemble)
# Each template has one {} where a description goes; default the paper's four.
templates: ["A picture of a {}", "A picture of a {}, a product", "A {}, a product", "{}"]
# A prompt file adding descriptions per label ("label: [descriptions]", or the format objm prompts tune
# writes; pkg://<package>/<file> allowed), e.g. pkg://objm_datasets/apc_descriptions.yaml; null = names only.
descriptions: null
include_label: true  # use the label name as a description too (false: the file's descriptions only)
clean_labels: true  # strip LVIS qualifiers and underscores from label names: "bow_(weapon)" -> "bow"; false = as written
