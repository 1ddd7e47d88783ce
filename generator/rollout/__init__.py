"""Rollouts of the player model over whole maps (the rollout issue; in progress).

``interpolate``: keyframes to 60 Hz poses, the one path both the candidate reward and the emitted trajectory
use. ``rollout``: one job (a player on a map) at a time, TorchSaber choosing among candidates. Stepping many
jobs together, the synthetic grid and ``psp generate`` come next.
"""
