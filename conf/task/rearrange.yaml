# What the robot does with the objects the matcher leaves unmatched (objm_robots.tasks.rearrange.RearrangeTask;
# every key is one of its constructor's keywords, checked before any episode).
#   objm rearrange scene.distractors=1 task.clear_distractors=true
# false: leave them where they stand (a distractor's success: not moved onto a goal);
# true: put each in the bin (its success: its centre ends inside the bin).
clear_distractors: false
# The bin: a rectangle on the table top (no body; world metres, the table centred at the origin,
# the robot at x = -0.52). The default lies outside the placement disc, in the arm's reach and
# in the overhead camera's view, by the robot's left hand.
bin_centre: [-0.29, 0.27]
# Its extent along x and y (metres).
bin_size: [0.18, 0.12]
