"""Rollouts of the player model over whole maps (issue "Rollouts and the synthetic grid"; in progress).

Today: ``interpolate`` — keyframes to 60 Hz poses, the one path both the candidate reward and the emitted
trajectory will use.
"""
