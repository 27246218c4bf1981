"""Data collection and the stabilization campaigns (§3.2, §3.6-3.7): runs, stats, plots, report."""
