"""Layer 2: Riemannian Gaussians on R³×S³×Rᵐ (density, mean, product, transform), KL divergences, log-space helpers."""
