_name_: lvis
# LVIS v1 cross-instance matching (paper Sec. IV, Table I "LVIS 8-way / 20-way"):
#   objm data fetch lvis --root DIR          # annotations + only the images these classes need
#   objm run dataset=lvis dataset.root=DIR n_way=8
# The paper's protocol scores n_problems=20000 problems at n_way=8 and n_way=20 (set n_problems=20000;
# the top-level default of 200 is a quick run).
root: null  # folder holding lvis_v1_<split>.json and COCO's train2017/ and val2017/ image folders
split: train  # train or val: which annotation file (lvis_v1_train.json / lvis_v1_val.json)
annotations: null  # explicit annotation JSON path; null = <root>/lvis_v1_<split>.json
min_area: 1024  # annotations with area under 32² = 1024 pixels are dropped
n_way: ${n_way}  # labels per problem; each gives one source and one target crop
n_problems: ${n_problems}  # problems per run (paper: 20000)
distractors: 0  # source-only crops per problem, of classes the problem does not use (0 = none, the paper's); [low, high] = drawn per problem
missing: 0  # labels per problem whose source crop is left out, so their targets have no partner (0 = none, the paper's); [low, high] = drawn per problem
padding: 0.1  # crop margin around the mask's box, a fraction of the box's longer side
background: keep  # keep the pixels around the object, or an RGB fill such as [0, 0, 0]
square: false  # pad the crop box to a square before the model's resize + 224 centre crop (keeps elongated objects whole); false = objm's default, the paper is silent
index_dir: null  # where the prepared index is kept; null = <root>/.objm-index, else the objm cache
crop_cache: true  # keep cut-out crops in the objm cache so each image is decoded once per crop
# The 40 graspable classes: exact LVIS v1 category names (a user list, or a YAML/text file path, replaces it;
# on the command line quote names with parentheses: dataset.classes="[mug,'orange_(fruit)']").
# Rule: rank the 1203 LVIS v1 categories by image_count in lvis_v1_train.json (training images holding the
# class) and take the 200 highest (image_count >= 595). Of those keep the physical objects a table-top arm
# with a parallel gripper can pick up and put down: free-standing (not a part or fixture: handle, knob, tag,
# faucet), hand-sized and portable (not furniture, appliances, vehicles, bats, skis, umbrellas, bottle caps),
# holding their shape (not cloth: clothing, napkins, towels, blankets), not worn on the body (hats, glasses,
# jewellery, watches), not animals or people, and not prepared dishes or portions (pizza, cake, sandwich,
# bread, bun, lettuce, condiment). Categories whose definition mostly covers other things were left out
# (control, speaker_(stero_equipment), tray, chopping_board). The comment gives each class's train rank.
classes:
  - plate  # 14
  - bowl  # 26
  - glass_(drink_container)  # 27
  - book  # 40
  - bottle  # 41
  - cellular_telephone  # 47
  - knife  # 63
  - vase  # 64
  - fork  # 65
  - box  # 74
  - banana  # 82
  - frisbee  # 84
  - basket  # 98
  - cup  # 106
  - teddy_bear  # 117
  - flowerpot  # 119
  - camera  # 122
  - mouse_(computer_equipment)  # 123
  - broccoli  # 125
  - tennis_ball  # 126
  - carrot  # 128
  - tomato  # 129
  - apple  # 131
  - toy  # 134
  - candle  # 136
  - spoon  # 137
  - remote_control  # 141
  - toilet_tissue  # 148
  - doughnut  # 151
  - wineglass  # 157
  - lightbulb  # 161
  - orange_(fruit)  # 166
  - mug  # 168
  - telephone  # 173
  - toothbrush  # 177
  - baseball  # 178
  - bucket  # 182
  - scissors  # 183
  - onion  # 192
  - water_bottle  # 196
