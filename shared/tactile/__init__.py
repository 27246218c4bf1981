"""Tactile signals, shared by training and serving: features (§2.3), Pac spectrum, labels (§3.3)."""
