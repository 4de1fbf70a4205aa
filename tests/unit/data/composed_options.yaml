# Every shipped matcher, extractor and segmenter option as `objm config show` composed it before
# conf/_model_options/ replaced the 12 copies of the model options (issue 13): OmegaConf.to_yaml of
# the composed node, key order included. A deliberate config change updates its entry here.
matcher/alexnet_s: '_name_: alexnet_s

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/clip_discrete: '_name_: clip_discrete

  model: ViT-B-32

  pretrained: openai

  labels: present

  present: ${oc.select:fidelity.semfeat_present,both}

  vocabulary: null

  auto_top: 16

  auto_per_crop: 3

  rule: ${oc.select:fidelity.clip_discrete_rule,paper}

  prompts: ${oc.select:prompts,null}

  normalise_semantic: false

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/clip_semfeat: '_name_: clip_semfeat

  model: ViT-B-32

  pretrained: openai

  labels: present

  present: ${oc.select:fidelity.semfeat_present,both}

  vocabulary: null

  auto_top: 16

  auto_per_crop: 3

  prompts: ${oc.select:prompts,null}

  normalise_semantic: false

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/clip_visual: '_name_: clip_visual

  model: ViT-B-32

  pretrained: openai

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/colour_hist: '_name_: colour_hist

  hue_bins: 30

  saturation_bins: 32

  pixels: ${oc.select:fidelity.colour_hist_pixels,crop}

  '
matcher/fused: "_name_: fused\nparts:\n- clip_visual\n- clip_semfeat\nweights:\n-\
  \ 0.5\n- 0.5\nnormalise: zscore\nallow_random_weights: false\ndevice: ${device}\n\
  batch_size: 64\nnum_workers: null\nprecision: ${oc.select:fidelity.precision,auto}\nbackground: keep\ncache: true\ncache_dtype: float32\n\
  part_args:\n  clip_visual:\n    _name_: clip_visual\n    model: ViT-B-32\n    pretrained:\
  \ openai\n    weights: null\n    allow_random_weights: ${...allow_random_weights}\n\
  \    device: ${...device}\n    batch_size: ${...batch_size}\n    num_workers: ${...num_workers}\n\
  \    precision: ${...precision}\n    background: ${...background}\n    cache: ${...cache}\n    cache_dtype: ${...cache_dtype}\n\
  \  clip_semfeat:\n    _name_: clip_semfeat\n    model: ViT-B-32\n    pretrained:\
  \ openai\n    labels: present\n    present: ${oc.select:fidelity.semfeat_present,both}\n\
  \    vocabulary: null\n    auto_top: 16\n    auto_per_crop: 3\n    prompts: ${oc.select:prompts,null}\n\
  \    normalise_semantic: false\n    weights: null\n    allow_random_weights: ${...allow_random_weights}\n\
  \    device: ${...device}\n    batch_size: ${...batch_size}\n    num_workers: ${...num_workers}\n\
  \    precision: ${...precision}\n    background: ${...background}\n    cache: ${...cache}\n    cache_dtype: ${...cache_dtype}\n"
matcher/ground_truth: '_name_: ground_truth

  by: auto

  '
matcher/random: '_name_: random

  seed: ${seed}

  '
matcher/resnet50_g: '_name_: resnet50_g

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/resnet50_s: '_name_: resnet50_s

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  cache: true

  cache_dtype: float32

  '
matcher/visual: "_name_: visual\nextractor:\n  _name_: timm\n  model: vit_small_patch14_dinov2.lvd142m\nweights: null\nallow_random_weights: false\ndevice: ${device}\nbatch_size: 64\nnum_workers: null\nprecision: ${oc.select:fidelity.precision,auto}\nbackground: keep\ncache: true\ncache_dtype: float32\n"
extractor/alexnet_conv3: '_name_: alexnet_conv3

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  '
extractor/clip: '_name_: clip

  model: ViT-B-32

  pretrained: openai

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  '
extractor/colour_hist: '_name_: colour_hist

  hue_bins: 30

  saturation_bins: 32

  pixels: crop

  '
extractor/resnet50_global: '_name_: resnet50_global

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  '
extractor/resnet50_spatial: '_name_: resnet50_spatial

  pretrained: IMAGENET1K_V1

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  '
extractor/timm: '_name_: timm

  model: vit_small_patch14_dinov2.lvd142m

  weights: null

  allow_random_weights: false

  device: ${device}

  batch_size: 64

  num_workers: null

  precision: ${oc.select:fidelity.precision,auto}

  background: keep

  '
segmenter/depth_tabletop: '_name_: depth_tabletop

  min_area: 80

  plane_threshold: 0.004

  min_height: 0.004

  max_height: 0.35

  edge_height: 0.02

  merge_colour: 25.0

  split_colour: 35.0

  ransac_iterations: 150

  sample: 3000

  drop_border: true

  refine: true

  refine_band: 2

  seed: 0

  padding: 0.1

  background: keep

  '
segmenter/sim_ground_truth: '_name_: sim_ground_truth

  min_area: 64

  padding: 0.1

  background: keep

  '
segmenter/uois: '_name_: uois

  checkpoint_dir: null

  dsn_weights: null

  rrn_weights: null

  device: ${device}

  precision: auto

  min_area: 250

  num_seeds: 200

  max_gms_iters: 10

  epsilon: 0.05

  sigma: 0.02

  subsample_factor: 5

  open_close_ksize: 9

  open_close: true

  largest_component: true

  rrn_padding: 0.25

  rrn_threshold: 0.5

  rrn_batch: 20

  final_close_morphology: auto

  seed: 0

  padding: 0.1

  background: keep

  '
