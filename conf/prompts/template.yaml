_name_: template
template: "A picture of a {}"  # exactly one {} where the label goes (the paper's prompt)
# Strip LVIS qualifiers and underscores: "bow_(weapon)" -> "bow"; false = the class name as written
# ("A picture of a crayola_24_ct": Table II's CLIP row, "the exact same wording as the original product name").
clean_labels: true  # true: cleaned names (above); false: the class name as written
