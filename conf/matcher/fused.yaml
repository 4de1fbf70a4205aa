defaults:
  - _self_
  # Each part's own options, under part_args.<name>: the shipped config of the two default parts
  # (matcher.part_args.clip_semfeat.labels=vocabulary, …), whose model options then follow the
  # fused matcher's (conf/_fused/part.yaml). Another part takes its constructor's defaults and the
  # fused matcher's model options, unless given its own: +matcher.part_args.<name>.<option>=<value>.
  - /matcher@part_args.clip_visual: clip_visual
  - /_fused/part@part_args.clip_visual
  - /matcher@part_args.clip_semfeat: clip_semfeat
  - /_fused/part@part_args.clip_semfeat

_name_: fused
parts: [clip_visual, clip_semfeat]  # the matchers combined (objm.matchers names, each once)
weights: [0.5, 0.5]  # one weight per part (>= 0, not all 0): S = sum of weight * normalise(part's S); sweep it with -m matcher.weights=[1,0],[0.5,0.5],[0,1]
normalise: zscore  # per problem and part: zscore ((S - mean) / std over the matrix), minmax ((S - min) / (max - min)) or none; a matrix with no spread becomes zeros
# The model options below go to every part that takes them (a part's own part_args.<name>.<option> wins).
allow_random_weights: false  # true: random initialisation of every model-backed part (tests and speed measurements only)
device: ${device}  # auto (cuda > mps > cpu), cpu, cuda, cuda:N or mps
batch_size: 64  # crops per forward pass
num_workers: null  # DataLoader preprocessing worker processes; null = several on a GPU, none on the CPU (in line, a batch at a time: the forward keeps the cores busy)
precision: ${oc.select:fidelity.precision,auto}  # (default auto, set in base.yaml's fidelity block) auto (fp16 on CUDA, else fp32), fp32, fp16 or bf16
background: keep  # keep: the crop as the dataset cut it; mask: pixels outside the mask painted the mean colour
cache: true  # embed each unique crop once, through the on-disk embedding cache (parts on one model share one pass)
cache_dtype: float32  # the cache's storage precision: float32, or float16 (half the disk)
