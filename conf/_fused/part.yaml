# The fused matcher's model options, handed to one of its parts (conf/matcher/fused.yaml applies this
# file to each part it composes, after the part's own config): each key follows the fused matcher's
# (matcher.batch_size=16 sets every part's), until the part is given its own
# (matcher.part_args.clip_semfeat.batch_size=16 sets that part's only).
allow_random_weights: ${...allow_random_weights}  # the fused matcher's allow_random_weights
device: ${...device}  # the fused matcher's device
batch_size: ${...batch_size}  # the fused matcher's batch_size
num_workers: ${...num_workers}  # the fused matcher's num_workers
precision: ${...precision}  # the fused matcher's precision
background: ${...background}  # the fused matcher's background
cache: ${...cache}  # the fused matcher's cache
cache_dtype: ${...cache_dtype}  # the fused matcher's cache_dtype
