"""Neural networks and their weights: one architecture per file, weights described as data."""
