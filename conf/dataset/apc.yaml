_name_: apc
# MIT-Princeton APC 2016 "Shelf & Tote" benchmark (Zeng et al., ICRA 2017), in the settings of
# Goodwin et al. (ICRA 2022) Table I. Get the data with:  objm data fetch apc --root DIR
#   objm run matcher=colour_hist dataset=apc dataset.root=DIR dataset.difficulty=hard
# Format, sources and the exact pair rules: datasets/objm_datasets/apc_format.py and apc_pairs.py.

# The extracted benchmark (the folder holding office/ and warehouse/); null = <objm cache>/datasets/apc.
root: null
# easy: same scene, close views | medium: same scene, diagonally opposite views |
# hard: different scenes, same setting (shelf-shelf, tote-tote) | hardest: shelf vs tote.
difficulty: easy
# The most problems (image pairs) to draw, by seed, from all candidate pairs; fewer if there are fewer.
n_problems: ${n_problems}
# The K labels (CLIP-SemFeat-K): the 39 objects exactly as cam.info.txt names them, in objectNames.mat
# order. A subset leaves the other objects out of crops and pair rules.
# Short descriptions of them for tuned prompts (the paper's CLIP+): objm_datasets/apc_descriptions.yaml.
classes:
  - barkely_hide_bones
  - cherokee_easy_tee_shirt
  - clorox_utility_brush
  - cloud_b_plush_bear
  - command_hooks
  - cool_shot_glue_sticks
  - crayola_24_ct
  - creativity_chenille_stems
  - dasani_water_bottle
  - dove_beauty_bar
  - dr_browns_bottle_brush
  - easter_turtle_sippy_cup
  - elmers_washable_no_run_school_glue
  - expo_dry_erase_board_eraser
  - fiskars_scissors_red
  - fitness_gear_3lb_dumbbell
  - folgers_classic_roast_coffee
  - hanes_tube_socks
  - i_am_a_bunny_book
  - jane_eyre_dvd
  - kleenex_paper_towels
  - kleenex_tissue_box
  - kyjen_squeakin_eggs_plush_puppies
  - laugh_out_loud_joke_book
  - oral_b_toothbrush_green
  - oral_b_toothbrush_red
  - peva_shower_curtain_liner
  - platinum_pets_dog_bowl
  - rawlings_baseball
  - rolodex_jumbo_pencil_cup
  - safety_first_outlet_plugs
  - scotch_bubble_mailer
  - scotch_duct_tape
  - soft_white_lightbulb
  - staples_index_cards
  - ticonderoga_12_pencils
  - up_glucose_bottle
  - womens_knit_gloves
  - woods_extension_cord
# Masks below each scene folder: the ground-truth label image (pixel = 6 x object id), or per-object
# masks with {object} in the pattern, e.g. masks/frame-{frame:06d}.{object}.mask.png.
mask_pattern: segm/frame-{frame:06d}.segm.png
# Per-object masks only: the largest pixel value that still counts as background (one for every object).
mask_threshold: 0
# Per-object masks only: each object's own threshold file below the scene folder, as the APC toolbox
# writes its predicted masks (runEval.m: mask = value / 65535 > the number in masks/<object>.thresh.txt),
# e.g. masks/{object}.thresh.txt; replaces mask_threshold. null = mask_threshold for every object.
threshold_pattern: null
# An object is present in a frame with at least this many mask pixels (the toolbox's evaluation ignores < 200).
min_area: 200
# Crop padding: a fraction of the object box's longer side, added on every side.
padding: 0.1
# keep: leave the pixels around the object; or an RGB triple, e.g. [0, 0, 0], filling them.
background: keep
# Pad the crop box to a square before the model's resize + 224 centre crop (keeps elongated objects whole);
# false = objm's default (the paper is silent on crop geometry).
square: false
# easy: two views are close when their camera centres are at most this x the nearest-view spacing apart ...
close_ratio: 1.5
# ... and their optical axes at most this many degrees apart (on the shelf grid: its 22 neighbour pairs).
close_max_angle: 25.0
# medium: per scene, this many disjoint view pairs of largest camera distance (the shelf grid's two diagonals).
opposite_views: 2
# Keep the index of which objects each frame shows in the objm cache (reading ~7,000 masks once).
cache: true
