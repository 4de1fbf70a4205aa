_name_: folder
# Your own image pairs, e.g. a real robot's goal and current images (the paper's Table III):
#   objm run matcher=colour_hist dataset=folder dataset.root=/data/my_pairs
#
# Format of ROOT (full text: datasets/objm_datasets/folder.py):
#   ROOT/pairs.yaml                        the problems (or pairs.csv: header source,target[,match_by])
#   ROOT/scenes/<scene_id>/rgb.png         required, 8-bit colour (or rgb.jpg)
#   ROOT/scenes/<scene_id>/depth.png       optional, 16-bit millimetres (not read by the benchmark)
#   ROOT/scenes/<scene_id>/objects.yaml    object_id -> {label: <class>, instance: <physical object>}
#   ROOT/scenes/<scene_id>/masks/<object_id>.png   one mask per object, non-zero = object
#       or ROOT/scenes/<scene_id>/instances.png    one label image, pixel = object id (1, 2, …), 0 = background
# pairs.yaml:
#   match_by: instance            # default of every pair: instance (same-instance) or label (cross-instance)
#   classes: [mug, bowl]          # optional: the K labels; default every label in objects.yaml files
#   pairs:
#     - {source: current_01, target: goal_01}
#     - {source: twins_current_01, target: twins_goal_01, match_by: label}

# The folder holding scenes/ and the pairs file (required).
root: null
# The pairs file below root; null = pairs.yaml, else pairs.csv.
pairs: null
# Default match rule of pairs that set none (overrides the pairs file's); null = the file's, else instance.
match_by: null
# The K labels for -K matchers; null = the pairs file's classes, else every label used.
classes: null
# The most problems: the first pairs of the file (one problem per pair); fewer if there are fewer pairs.
n_problems: ${n_problems}
# Objects with fewer mask pixels are left out of that image (too occluded to match).
min_area: 64
# Crop padding: a fraction of the object box's longer side, added on every side.
padding: 0.1
# keep: leave the pixels around the object; or an RGB triple, e.g. [0, 0, 0], filling them.
background: keep
# Pad the crop box to a square before the model's resize + 224 centre crop (keeps elongated objects whole);
# false = objm's default (the paper is silent on crop geometry).
square: false
