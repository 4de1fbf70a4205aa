# @package _global_
# The paper's robot protocol (Table III), in simulation: 20 goal scenes of 2-10 objects,
# 3 rearrangements of each (60 episodes), same- and cross-instance. Sweep the matchers:
#   objm rearrange -m experiment=table3_sim matcher=random,colour_hist,clip_semfeat,clip_discrete
# Each job prints its matching accuracy beside the paper's and its rearrangement success;
# the sweep ends with Table III, one row per matcher. The current scenes keep the paper's
# "occasional occlusion, no dense clutter" through scene.occlusion (rearrange.yaml's default).
scene:
  n_objects: [2, 10]
  rearrangements_per_goal: 3
episodes: 60
hydra:
  sweeper:
    params:
      # Both settings of Table III in one sweep (add matchers on the command line).
      scene.setting: same_instance,cross_instance
