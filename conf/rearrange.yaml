# objm rearrange: the paper's robot experiment in simulation. A goal image, a current
# scene, segmentation, matching, a top-down grasp, a mask-based collision planner,
# pick-and-place, and the measured success.
#   objm rearrange matcher=clip_semfeat scene.n_objects=6 scene.setting=cross_instance episodes=20 seed=0
defaults:
  - base
  - paths: default
  - robot: pybullet_panda
  # The task's scenes: conf/scene/tabletop.yaml (scene.n_objects=6 …).
  - scene: tabletop
  # What is done with unmatched objects: conf/task/rearrange.yaml (task.clear_distractors=true …).
  - task: rearrange
  - segmenter: sim_ground_truth
  # ground_truth needs no weights, so the simulated robot runs offline; any matcher works.
  - matcher: ground_truth
  - assigner: hungarian
  - prompts: template
  # This file's own settings come before the experiment, so a preset can change them.
  - _self_
  - optional experiment: null
  # Machine-local settings (README "Local settings"), last so they win over the rest; absent: nothing.
  - optional local: default
  - override hydra/job_logging: objm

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
