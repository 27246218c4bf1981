"""Test and bench scaffolding on the real bus: a heartbeat service, round-trip timing."""
