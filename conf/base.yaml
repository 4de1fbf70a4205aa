# Settings every objm command shares. Commands' primary configs (run.yaml, …) include it.
# Top-level knobs: plugin configs interpolate them (e.g. `n_way: ${n_way}`), so one
# override on the command line reaches every part that needs it.

# Number of objects per problem (the paper's N-way): N labels, one source and one target object each.
n_way: 8
# Number of matching problems to generate and score.
n_problems: 200
# Seed of problems, scenes and random matchers; recorded in results.json.
seed: 0
# Where models run: auto (cuda > mps > cpu), cpu, cuda, cuda:N or mps.
device: auto
# Problems a dataset cannot build (unreadable image, …) go to failures.jsonl and the run
# goes on; it stops once more than this fraction of n_problems (and at least one) failed;
# 0 allows no failure at all.
max_failure_rate: 0.05
# Problems are processed in chunks of this many: a matcher with a `prepare(crops)` method
# embeds each chunk's unique crops in large batches before the per-problem matching.
chunk_size: 256
# Score only one shard of the problems: "i/n" keeps problem k (the k-th of the dataset, e.g.
# sim:000042 is k=42) when k % n == i, so one benchmark spreads over n jobs, e.g.
# `objm run -m shard=0/4,1/4,2/4,3/4`; `objm report` merges the shards into exactly the
# unsharded numbers. Other shards' problems are never built. null = every problem.
shard: null
# The paper's choices that belong to one matcher each (README "Fidelity"). The matchers'
# configs read them from here, so a preset (experiment=table1_apc, …) can pin them for every
# matcher of a sweep; `matcher.<key>=…` on the command line still wins for one run.
fidelity:
  clip_discrete_rule: paper  # CLIP-Discrete: paper = same predicted label is a match; hungarian = objm's tie-break + assigner
  semfeat_present: both  # CLIP-SemFeat-N / -Discrete labels: both = present in both scenes (Table I); target = the target's
  colour_hist_pixels: crop  # ColourHist: crop = "all pixels in an image" (the paper); mask = the object's pixels only
  precision: auto  # model-backed matchers' precision: auto = fp32 on the CPU, fp16 on CUDA; the paper's presets pin fp32 (bf16: faster on AMX CPUs, agreement in benchmarks/precision_agreement.py)
# Write PNGs into the run directory's plots/: the match visualisation and the similarity heat
# map of the first `plot_problems` problems this run scores, and of `plot_problem` (an id such
# as sim:000042, rebuilt if an earlier run already scored it). Changing these three knobs
# never makes a run directory "another config".
plots: true
plot_problems: 1
plot_problem: null

hydra:
  job:
    # Keep the launch directory as the working directory (paths on the command line mean what they say).
    chdir: false
  run:
    # One directory per run; choose it with hydra.run.dir=DIR (rerunning into it resumes).
    # (outputs/… unless paths.output_dir is set: conf/paths/default.yaml)
    dir: ${oc.select:paths.output_dir,outputs}/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    # objm <command> -m …: one sub-directory per job.
    dir: ${oc.select:paths.output_dir,outputs}/${hydra.job.name}-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
