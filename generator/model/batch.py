"""The tensors one training or sampling step reads: the contract between the data pipeline and the networks.

Motion is in *raw* keyframe features (``keyframes.py``: head xyz + 6-D rotation, each hand's xyz relative to
the head and its rotation relative to the head's); the model normalises with statistics it keeps. Objects are
padded to the largest count in the batch (at most the config's ``max_*``) with a mask, True where an object
is present. Exemplars are flattened over the batch: exemplar ``e`` belongs to item ``ex_item[e]``; an item
has ``n_ref[b]`` of them (0 … max_ref), so absent exemplars cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

# object feature widths (gamestate.py builds them; the networks size their input layers from these)
TIME_PERIODS = (0.1, 0.15, 0.25, 0.4, 0.6, 1.0, 1.6, 2.5, 4.0)  # s: sin/cos codes resolvable to a frame
TIME_DIM = 1 + 2 * len(TIME_PERIODS)  # raw Δt + sin/cos per period
NOTE_DIM = TIME_DIM + 12  # lane, layer, colour (2), cut vector (2), dot, angle, kind (4)
BOMB_DIM = TIME_DIM + 2  # lane, layer
WALL_DIM = TIME_DIM + 6  # lane, layer, width, height, duration, Δt of the end


@dataclass(frozen=True)
class GameState:
    """Objects ahead of B chunk starts: features (B, n, DIM) float32 and masks (B, n) bool."""

    notes: torch.Tensor
    notes_mask: torch.Tensor
    bombs: torch.Tensor
    bombs_mask: torch.Tensor
    walls: torch.Tensor
    walls_mask: torch.Tensor

    def to(self, device) -> GameState:
        return GameState(*(getattr(self, f.name).to(device) for f in fields(self)))

    def index(self, idx: torch.Tensor) -> GameState:
        return GameState(*(getattr(self, f.name)[idx] for f in fields(self)))

    @staticmethod
    def from_arrays(arrays: dict) -> GameState:
        """From ``gamestate.gather``'s numpy arrays (same field names)."""
        return GameState(*(torch.from_numpy(arrays[f.name]) for f in fields(GameState)))


@dataclass(frozen=True)
class Batch:
    """One step's items. B items, E exemplars in all. float32 unless said."""

    history: torch.Tensor  # (B, H, 27) raw features of the committed keyframes before the chunk
    game: GameState  # objects ahead of each chunk's first keyframe
    ex_history: torch.Tensor  # (E, H, 27)
    ex_chunk: torch.Tensor  # (E, T, 27)
    ex_game: GameState  # (E, …) objects ahead of each exemplar chunk
    ex_item: torch.Tensor  # (E,) int64 item of each exemplar, non-decreasing
    n_ref: torch.Tensor  # (B,) int64 exemplars per item
    target: torch.Tensor | None = None  # (B, T, 27) the true chunk (None when sampling)
    ex_player: torch.Tensor | None = None  # (E,) int64 player of each exemplar (training: the style contrast)
    ex_skill: torch.Tensor | None = None  # (E,) float32 skill of each exemplar's player (training: the skill target)

    @property
    def size(self) -> int:
        return int(self.history.shape[0])

    def to(self, device) -> Batch:
        moved = {}
        for f in fields(self):
            v = getattr(self, f.name)
            moved[f.name] = None if v is None else v.to(device)
        return Batch(**moved)
