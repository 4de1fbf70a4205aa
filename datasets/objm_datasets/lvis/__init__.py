"""The LVIS dataset (``dataset=lvis``): problems of crops from LVIS v1 annotations.

Modules, lowest first: :mod:`~objm_datasets.lvis.json` (streaming the annotation JSON),
:mod:`~objm_datasets.lvis.classes` (splits, class lists), :mod:`~objm_datasets.lvis.index`
(the per-class annotation index), :mod:`~objm_datasets.lvis.fetch` (``objm data fetch lvis``),
:mod:`~objm_datasets.lvis.dataset` (:class:`LvisDataset`, the plugin).
"""

from objm_datasets.lvis.classes import SPLITS, default_classes, read_class_list
from objm_datasets.lvis.dataset import LvisDataset, LvisPlan

__all__ = ["LvisDataset", "LvisPlan", "SPLITS", "default_classes", "read_class_list"]
