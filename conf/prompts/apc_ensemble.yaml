_name_: apc_ensemble  # Table II's CLIP++ row: the paper's four formats x the shipped APC descriptions, averaged
# The paper's four formats (Table II), each with one {} where a description goes.
templates: ["A picture of a {}", "A picture of a {}, a product", "A {}, a product", "{}"]
# "Around 5 short descriptions" per object: the shipped APC file has 5 per label -> 4 x 5 = 20 prompts.
descriptions: pkg://objm_datasets/apc_descriptions.yaml
include_label: false  # the paper's ensemble is descriptions only; true adds the product name as a 6th description
clean_labels: false  # the product name as written ("crayola_24_ct"), if include_label=true adds it
