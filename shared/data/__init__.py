"""Trials on disk: the dataset format, the fixed split, where the real recordings are, summaries."""
