"""vtmodels: encoders, fusion, heads, losses and self-supervised representation training."""
