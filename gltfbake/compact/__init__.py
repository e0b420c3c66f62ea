"""Compact replays: the plan and its measurement, regions, bases, target quantisation."""
