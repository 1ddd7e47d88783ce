"""The world model's version: what the builder writes into a world's manifest and the reader checks.

Bump WORLD_VERSION whenever map generation, players, the motion model or the draws change: stored plays are
regenerated from draws by the current code, so a world is only readable by the version that built it. Its own
module so that the builder (which writes it) and the store (which checks it) both import it at module top.
"""

WORLD_VERSION = 6
