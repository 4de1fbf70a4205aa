_name_: sim
setting: same_instance  # same_instance (same objects, match by instance) | cross_instance (each class shown by twins, match by label)
difficulty: easy  # easy (same scene, views 20° apart) | medium (same scene, opposite views) | hard (rearranged, same table) | hardest (rearranged, other table, background and light)
n_way: ${n_way}  # classes (objects) per problem; at most the catalogue's number of classes (12 built in)
n_problems: ${n_problems}  # problems to generate
image_size: [320, 240]  # rendered image [width, height] in pixels
catalogue: null  # a user catalogue YAML that extends the built-in one (format: robots/objm_robots/world/catalogue.yaml); null = built-in only
padding: 0.1  # crop padding, a fraction of the object box's longer side
background: keep  # crop pixels outside the object mask: keep, or an RGB fill such as [0, 0, 0]
square: false  # pad the crop box to a square before the model's resize + 224 centre crop (keeps elongated objects whole); false = objm's default, the paper is silent
min_area: 64  # objects with fewer visible pixels are left out of that side of a problem
cache: true  # keep rendered images and built problems in the on-disk cache ($OBJM_CACHE_DIR/sim/renders, sim/problems), so a rerun renders nothing and reads each problem's crops from one file
camera_distance: 0.8  # camera distance from the table centre in metres
fov: 50.0  # vertical field of view in degrees
elevation: [40.0, 60.0]  # [low, high] camera elevation range in degrees above the table
view_change: 20.0  # azimuth difference in degrees between the two views of easy problems
shadows: true  # render shadows (about twice the render time)
distractors: 0  # source-only objects per problem, of classes no target has (0 = none, the paper's); [low, high] = drawn per problem
missing: 0  # targets per problem whose partner is left out of the source (0 = none, the paper's); [low, high] = drawn per problem
