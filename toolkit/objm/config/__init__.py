"""Configuration: composing Hydra configs from objm's tree and the plugins' entry points, and launching jobs."""
