# objm rearrange: the paper's robot experiment in simulation. A goal image, a current
# scene, segmentation, matching, a top-down grasp, a mask-based collision planner,
# pick-and-place, and the measured success.
#   objm rearrange matcher=clip_semfeat scene.n_objects=6 scene.setting=cross_instance episodes=20 seed=0
defaults:
  - base
  - robot: pybullet_panda
  - segmenter: sim_ground_truth
  # ground_truth needs no weights, so the simulated robot runs offline; any matcher works.
  - matcher: ground_truth
  - assigner: hungarian
  - prompts: template
  # This file's own settings come before the experiment, so a preset can change them.
  - _self_
  - optional experiment: null
  - override hydra/job_logging: objm

scene:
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
# Episodes to run; episode i depends only on (seed, i), so a rerun into the same
# hydra.run.dir skips the finished ones.
episodes: 5
# An object is in place within this distance of its goal (centimetres).
success_cm: 3.0
# Retries of a failed grasp (or a place that missed) before the object is skipped.
grasp_retries: 2
# Write each episode's pictures: episode_NNN/overview.png (goal | initial | final) and matches.png.
pictures: true
# Also write a video of each rollout (episode_NNN/rollout.<record_format>).
record: false
# gif (Pillow) or mp4 (OpenCV).
record_format: gif
