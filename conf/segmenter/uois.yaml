_name_: uois
checkpoint_dir: null  # folder of the UOIS-Net-3D checkpoints (github.com/chrisdxie/uois, "Models"): DepthSeedingNetwork_3D_TOD_checkpoint.pth, RRN_OID_checkpoint.pth
dsn_weights: null  # the Depth Seeding Network checkpoint, if not in checkpoint_dir
rrn_weights: null  # the Region Refinement Network checkpoint (RRN_OID_* trained on real images, RRN_TOD_* on synthetic), if not in checkpoint_dir
device: ${device}  # where the networks run (auto, cpu, cuda, cuda:N, mps)
precision: auto  # auto: fp16 on CUDA, fp32 elsewhere; or fp32, fp16, bf16
min_area: 250  # clusters and final masks with fewer pixels are dropped (the authors: 500 at 640x480, camera about 1 m away)
num_seeds: 200  # mean-shift seeds
max_gms_iters: 10  # mean-shift iterations
epsilon: 0.05  # climbed seeds closer than this are one object (metres)
sigma: 0.02  # mean-shift Gaussian bandwidth (metres)
subsample_factor: 5  # every k-th centre vote enters the density
open_close_ksize: 9  # elliptic kernel of the open/close morphology (pixels)
open_close: true  # open and close each initial mask
largest_component: true  # keep each initial mask's largest connected component
rrn_padding: 0.25  # RRN crop padding around a mask's box, a fraction of its size
rrn_threshold: 0.5  # probability above which a refined pixel belongs to the object
rrn_batch: 20  # crops refined at once
final_close_morphology: auto  # open/close the refined masks; auto: for an RRN trained on synthetic data (TOD/TableTop in its name)
seed: 0  # mean-shift seed (a fixed one makes the segmentation repeatable)
padding: 0.1  # crop padding, a fraction of the object box's longer side
background: keep  # keep: the pixels around the object as they are; or an RGB triple painted outside its mask
