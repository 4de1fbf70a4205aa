_name_: apc_descriptions  # the shipped short descriptions of the 39 APC objects: Table II's CLIP+ row
path: pkg://objm_datasets/apc_descriptions.yaml  # the descriptions file inside objm_datasets (label: [descriptions])
templates: ["A picture of a {}"]  # the paper's prompt, each description in it; null = the file's, else this one
max_descriptions: 1  # CLIP+ is one tuned short description per object: the file's first; null = all (averaged)
missing: error  # a label the file lacks: error, or label (its name in the templates)
clean_labels: true  # clean the label names that stand in for missing entries (none with missing=error)
