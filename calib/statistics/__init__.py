"""Statistics and linear algebra: adequacy, per-leg trends, variance components, Fisher information,
whitening."""
