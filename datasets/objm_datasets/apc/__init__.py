"""The Amazon Picking Challenge dataset (``dataset=apc``): shelf-bin image pairs as problems.

Modules, lowest first: :mod:`~objm_datasets.apc.format` (the benchmark's files),
:mod:`~objm_datasets.apc.masks` (their masks and thresholds),
:mod:`~objm_datasets.apc.pairs` (which frame pairs make problems), :mod:`~objm_datasets.apc.dataset`
(:class:`ApcDataset`, the plugin).
"""

from objm_datasets.apc.dataset import (APC_OBJECTS, BENCHMARK_URL, DESCRIPTIONS_FILE, DIFFICULTIES, ApcDataset,
                                       default_root)

__all__ = ["ApcDataset", "APC_OBJECTS", "DIFFICULTIES", "BENCHMARK_URL", "DESCRIPTIONS_FILE", "default_root"]
