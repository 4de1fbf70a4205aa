# Where objm writes and reads on this machine (README "Local settings"). Set one on the command line
# (paths.output_dir=/scratch/objm) or for good in conf/local/default.yaml. Paths decide where things go,
# not what a run computes: a command fills in the values that refer to them and drops this node, so it
# is never part of a run directory's config.yaml (nor of what a resume or `objm report` compares).
output_dir: outputs  # run directories: <output_dir>/<command>/<date_time>; sweeps: <output_dir>/<command>-multirun/<date_time>
cache_dir: ${oc.env:OBJM_CACHE_DIR,null}  # the cache (renders, embeddings, weights): read from $OBJM_CACHE_DIR (null = $XDG_CACHE_HOME/objm or ~/.cache/objm); set that variable, not this key
data_dir: null  # a folder of datasets, for your own interpolations, e.g. dataset.root='${paths.data_dir}/apc'
