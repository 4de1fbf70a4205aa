"""Pretrained weights: where they come from (sources, spec_memo), how they are found or fetched (resolve, fetch,
network) and how checkpoints load (checkpoints)."""
