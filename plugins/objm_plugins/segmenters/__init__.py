"""Built-in segmenters (entry-point group ``objm.segmenters``): image → object crops.

Every segmenter answers ``segment(rgb, depth=None, camera=None) -> list[Crop]``; the
built-in ones also answer ``masks(...)`` with full-image masks, which the robot needs to
know where each object is.

- ``sim_ground_truth``: the renderer's segmentation buffer (an oracle for the simulator).
- ``depth_tabletop``: no learning — the table plane fitted and removed from depth,
  connected components, a minimum area, and colour refinement of the edges.
- ``uois``: UOIS-Net-3D (depth seeding, mean shift, RGB region refinement) from the
  authors' checkpoints at a local path.
"""
