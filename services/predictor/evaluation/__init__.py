"""Offline evaluation of slip models (§4.1-4.4): the plan, the runs, plots and the report."""
