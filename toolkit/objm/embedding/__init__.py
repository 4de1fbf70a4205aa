"""Turning crops into feature vectors once: the on-disk embedding cache and device selection."""
