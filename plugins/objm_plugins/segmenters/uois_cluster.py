"""Gaussian mean shift over the DSN's predicted object centres (UOIS-Net-3D's clustering).

Every object pixel votes for its object's centre (its 3D point plus the predicted
offset). Seeds are drawn far apart ("smart" seeds: each new one with probability
proportional to its distance from the nearest seed so far), climb the kernel density of
the subsampled votes for a fixed number of iterations, and seeds that end within
``epsilon`` of each other are one cluster; every vote then takes the label of its
nearest climbed seed.

Two departures from the authors' code, neither changing the result where theirs is
defined: the seeds come from a seeded :class:`torch.Generator` instead of NumPy's and
torch's global random state (so a segmentation is repeatable), and when there are fewer
votes than seeds only as many seeds are drawn as there are votes (their code left the
remaining rows of an uninitialised tensor in the seed matrix).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["GaussianMeanShift"]


@dataclass
class GaussianMeanShift:
    """Mean shift with a Gaussian kernel.

    Attributes:
        num_seeds: seeds climbed (the authors: 200).
        max_iters: hill-climbing iterations (10).
        epsilon: climbed seeds closer than this are one cluster (metres; 0.05).
        sigma: kernel bandwidth (metres; 0.02).
        subsample_factor: every k-th vote enters the density (5).
        batch_size: seeds updated at once (memory bound only).
        seed: the seed generator's seed.
    """

    num_seeds: int = 200
    max_iters: int = 10
    epsilon: float = 0.05
    sigma: float = 0.02
    subsample_factor: int = 5
    batch_size: int = 1000
    seed: int = 0

    def fit(self, votes: Any) -> tuple[Any, Any]:
        """Cluster the votes.

        Args:
            votes: (n, d) float tensor (n ≥ 1).

        Returns:
            ``(labels, centres)``: (n,) long labels 0..K-1 and (K, d) cluster centres (the
            mean of the climbed seeds of each cluster).
        """
        import torch

        x = votes[:: max(1, int(self.subsample_factor))]
        seeds = self._smart_seeds(x)
        climbed = self._climb(x, seeds)
        # Relabel 0..K-1 (a label whose seeds were all taken over by a later one is gone).
        _, seed_labels = torch.unique(self._components(climbed), return_inverse=True)
        nearest = torch.cdist(votes, climbed).argmin(dim=1)
        k = int(seed_labels.max()) + 1
        centres = torch.stack([climbed[seed_labels == j].mean(dim=0) for j in range(k)])
        return seed_labels[nearest], centres

    def _smart_seeds(self, x: Any) -> Any:
        import torch

        n = x.shape[0]
        m = min(int(self.num_seeds), n)
        gen = torch.Generator(device="cpu").manual_seed(int(self.seed))
        first = int(torch.randint(n, (1,), generator=gen))
        chosen = [first]
        nearest = torch.linalg.norm(x - x[first], dim=1)
        for _ in range(1, m):
            weights = nearest.double().cpu()
            if float(weights.sum()) <= 0:  # every vote sits on a seed already
                break
            i = int(torch.multinomial(weights, 1, generator=gen))
            chosen.append(i)
            nearest = torch.minimum(nearest, torch.linalg.norm(x - x[i], dim=1))
        return x[chosen].clone()

    def _climb(self, x: Any, z: Any) -> Any:
        import torch

        for _ in range(int(self.max_iters)):
            new = torch.empty_like(z)
            for i in range(0, z.shape[0], self.batch_size):
                w = torch.exp(-0.5 / self.sigma ** 2 * torch.cdist(z[i:i + self.batch_size], x) ** 2)
                new[i:i + self.batch_size] = (w / w.sum(dim=1, keepdim=True).clamp_min(1e-30)) @ x
            z = new
        return z

    def _components(self, z: Any) -> Any:
        """Seeds within ``epsilon`` of an unlabelled seed share its label (the mode of the
        labels already there, if any): the authors' greedy connected components."""
        import torch

        labels = torch.full((z.shape[0],), -1, dtype=torch.long, device=z.device)
        k = 0
        for i in range(z.shape[0]):
            if labels[i] != -1:
                continue
            near = torch.linalg.norm(z - z[i], dim=1) <= self.epsilon
            taken = labels[near]
            taken = taken[taken != -1]
            if len(taken):
                label = int(torch.mode(taken).values)
            else:
                label, k = k, k + 1
            labels[near] = label
        return labels
