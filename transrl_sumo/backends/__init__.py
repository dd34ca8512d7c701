"""Engines of SUMO episodes: local subprocesses or Ray (actors for envs, tasks for sweeps)."""
