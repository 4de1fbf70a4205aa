"""The paper's method as small pure modules: crops, similarity (C = v sᵀ, S = C_t C_sᵀ), assignment (argmax, Hungarian) and the accuracy metric."""
