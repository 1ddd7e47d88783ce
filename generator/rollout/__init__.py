"""Rollouts of the player model over whole maps, and the synthetic grid made of them.

``interpolate``: keyframes to 60 Hz poses, the one path both the candidate reward and the emitted trajectory
use. ``rollout``: many jobs (a player on a map each) stepped together, TorchSaber rating every candidate chunk.
``selection``: which candidate a job keeps (best, argmax, skill-matched) and which rows are predictions.
``grid``: the job table of a workspace's pairs, run in resumable shards (``psp generate``).
"""
