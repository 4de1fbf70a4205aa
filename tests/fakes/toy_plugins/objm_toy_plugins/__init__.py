"""Test-only plugins: a fast synthetic dataset and a matcher that can be made to fail.

Installed by the ``toy_plugins`` fixture (tests/conftest.py), which copies this folder's
parent — the package and its ``objm_toy_plugins-1.0.dist-info`` (entry points ``toy`` in
``objm.datasets``, ``flaky`` in ``objm.matchers``) — into the test's tmp folder.
"""

import time

import numpy as np

from objm.errors import ConfigError
from objm.types import Crop, MatchingProblem, ProblemFailure

COLOURS = {"red": (220, 30, 30), "green": (30, 200, 40), "blue": (30, 40, 220), "yellow": (230, 220, 30),
           "cyan": (30, 210, 220), "magenta": (210, 40, 200), "orange": (240, 140, 20), "grey": (128, 128, 128)}


class ToyDataset:
    """Coloured squares: problem i depends only on (seed, i)."""

    def __init__(self, n_way=4, n_problems=20, delay=0.0, size=12, fail_every=0):
        self.classes = sorted(COLOURS)
        if n_way > len(self.classes):
            raise ConfigError(f"n_way={n_way} but dataset 'toy' has {len(self.classes)} classes; use n_way<={len(self.classes)}")
        self.n_way, self.n_problems, self.delay, self.size = n_way, n_problems, delay, size
        self.built = 0
        self.fail_every = fail_every

    def _crop(self, rng, label, key):
        img = np.clip(np.array(COLOURS[label])[None, None, :] + rng.normal(0, 12, (self.size, self.size, 3)), 0, 255)
        return Crop(image=img.astype(np.uint8), mask=np.ones((self.size, self.size), bool), label=label,
                    instance=label, key=key)

    def problem(self, seed, i):
        rng = np.random.default_rng([seed, i])
        labels = list(rng.choice(self.classes, self.n_way, replace=False))
        order = rng.permutation(self.n_way)
        source = [self._crop(rng, labels[j], f"toy:{seed}/{i}/s{j}") for j in order]
        target = [self._crop(rng, lab, f"toy:{seed}/{i}/t{j}") for j, lab in enumerate(labels)]
        self.built += 1
        if self.delay:
            time.sleep(self.delay)
        return MatchingProblem(id=f"toy:{i:05d}", source=source, target=target, labels=self.classes)

    def problems(self, seed, *, skip=None):
        for i in range(self.n_problems):
            if skip and f"toy:{i:05d}" in skip:
                continue
            if self.fail_every and i % self.fail_every == self.fail_every - 1:
                yield ProblemFailure(id=f"toy:{i:05d}", reason="cannot read image", path=f"/data/{i}.png")
                continue
            yield self.problem(seed, i)


class FlakyMatcher:
    """Colour-mean matcher; a test sets `interrupt_at` to raise KeyboardInterrupt on that call."""
    calls = 0
    interrupt_at = 0  # set by tests, not by config: a resumed run must have the same config

    def __init__(self, scale=1.0):
        self.scale = scale

    def similarity(self, source, target, labels):
        FlakyMatcher.calls += 1
        if FlakyMatcher.interrupt_at and FlakyMatcher.calls == FlakyMatcher.interrupt_at:
            raise KeyboardInterrupt
        ms = np.array([c.image.reshape(-1, 3).mean(0) for c in source])
        mt = np.array([c.image.reshape(-1, 3).mean(0) for c in target])
        return -self.scale * np.linalg.norm(mt[:, None] - ms[None], axis=-1)
