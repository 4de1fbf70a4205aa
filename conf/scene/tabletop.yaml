# The rearrangement task's scenes (objm_robots.tasks.rearrange.RearrangeTask; every key is one of its
# constructor's keywords, checked before any episode: an unknown key is a one-line error).
#   objm rearrange scene.n_objects=6 scene.setting=cross_instance
# Objects per scene (the paper: 2-10), or [low, high] to draw it per goal scene.
n_objects: 4
# same_instance: the current scene holds the goal's objects; cross_instance: their twins.
setting: same_instance
# Current scenes drawn per goal scene (the paper: 3); episode e uses goal e // this.
rearrangements_per_goal: 1
# A catalogue YAML that extends the built-in one; null = the robot's graspable catalogue
# (the built-in one with the instances the Panda hand cannot span resized).
catalogue: null
# Least clearance between objects (metres): room for the fingers (no dense clutter).
gap: 0.05
# Objects stand inside this disc around the table centre (metres).
placement_radius: 0.27
# Seconds of physics that let a new scene come to rest before it is photographed.
settle_s: 0.5
# Occasional occlusion, no dense clutter (the paper's protocol): the probability that a
# current scene stands one object 3 mm behind a taller one, radially outward from the
# overhead camera, so that the tall one hides a strip of it (from 1.2 m, 5-16% of it).
# Only a low object (domino, wooden block) behind a flat-topped taller one can be hidden
# from straight above, so a scene without such a pair stays unoccluded: at 0.5 about one
# 4-object scene in eight and one Table III scene in five has an occluded object.
# 0 = never. Each object's measured visible_fraction is in episodes.jsonl and results.json.
occlusion: 0.5
# Beyond the paper (README "Open-world rearrangement"): current objects of classes the goal
# does not hold, or [low, high] drawn per episode. 0 = none (the paper's scenes, unchanged).
distractors: 0
# Goal objects left out of the current scene (reported missing, not attempted), or [low, high]. 0 = none.
missing: 0
