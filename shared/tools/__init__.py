"""Operator tools on a running stack: status and echo, record, models, the demo."""
