# Settings every model-backed extractor shares, kept here once. conf/extractor/{alexnet_conv3,clip,
# resnet50_global,resnet50_spatial,timm}.yaml pull them in after their own keys (`- _self_` first in
# their defaults list, so the composed config reads _name_, the model's keys, then these); the model-backed
# matchers get them through matcher.yaml beside this file. An option file does not set these keys itself
# (this file would win): change one on the command line (extractor.batch_size=16) or in an experiment preset.
weights: null  # a local checkpoint file or folder; wins over the cache (else: cache, then download unless offline)
allow_random_weights: false  # true: random initialisation, no lookup or download (tests and speed measurements only)
device: ${device}  # auto (cuda > mps > cpu), cpu, cuda, cuda:N or mps
batch_size: 64  # crops per forward pass
num_workers: null  # DataLoader preprocessing worker processes; null = several on a GPU, none on the CPU (in line, a batch at a time: the forward keeps the cores busy)
precision: ${oc.select:fidelity.precision,auto}  # (default auto, set in base.yaml's fidelity block) auto (fp16 on CUDA, else fp32), fp32, fp16 or bf16; the embedding cache keeps each precision apart
background: keep  # keep: the crop as the dataset cut it; mask: pixels outside the mask painted the mean colour
