"""Turning crops into feature vectors once: the on-disk embedding cache (:mod:`~objm.embedding.cache`,
:mod:`~objm.embedding.embedder`), device selection (:mod:`~objm.embedding.devices`) and the
embedding-matcher base third-party matchers subclass (:mod:`~objm.embedding.matcher`)."""
