"""Pretrained weights: where they come from (sources), how they are found or fetched (resolve, fetch) and how checkpoints load (checkpoints)."""
