"""World size presets and their validation.

One frozen dataclass holds every number that shapes a synthetic world; ``preset(name)`` gives the
named scales (``micro`` is for tests, ``tiny`` for laptops and CI, ``small`` ≈ 5× tiny, ``paper`` the
Robo-Saber holdout scale for GPU machines). Bad values raise :class:`WorldError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from generator.errors import WorldError

DIFFICULTIES = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")


@dataclass(frozen=True)
class WorldConfig:
    scale: str = "tiny"
    n_songs: int = 1400  # songs (map folders); each holds 2-4 difficulties (3 on average)
    diffs_per_song: tuple[int, int] = (2, 4)  # min, max difficulties per song (consecutive levels)
    n_players: int = 4000
    plays_per_player_median: float = 24.0  # lognormal: a few players play many maps
    plays_per_player_sigma: float = 0.55
    max_plays_per_player: int = 200
    popularity_sigma: float = 0.5  # song popularity, lognormal (× a per-difficulty factor): heavy tail
    skill_width: float = 1.3  # how far from their skill players stray (in difficulty levels)
    # short songs keep tiny's bill small (≈ 6 min on 2 cores, world 5); 24 plays a player over 4 000 players give the
    # paper split of tiny |N| ≈ 220 and |R| ≈ 360 (psp fit defaults; benchmarks/RESULTS.md)
    song_seconds: tuple[float, float] = (7.0, 10.0)
    maps_per_chunk: int = 48  # map difficulties per plays chunk (unit of resumption)
    rate: float = 60.0  # trajectory frame rate, Hz
    # stretch of the general skill's upper tail (players.stretch_tail; players.ELITE_SKILL_TAIL reaches real
    # leaderboards' top); 0 keeps today's draws and world files
    skill_tail: float = 0.0

    def validate(self) -> WorldConfig:
        def bad(field: str, problem: str) -> WorldError:
            return WorldError(problem, field=field, hint=f"scale preset {self.scale!r}")

        for f in ("n_songs", "n_players", "max_plays_per_player", "maps_per_chunk"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise bad(f, f"expected a positive integer, got {v!r}")
        lo, hi = self.diffs_per_song
        if not (1 <= lo <= hi <= len(DIFFICULTIES)):
            raise bad("diffs_per_song", f"expected 1 <= min <= max <= 5, got {self.diffs_per_song!r}")
        for f in ("plays_per_player_median", "plays_per_player_sigma", "popularity_sigma", "skill_width", "rate"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise bad(f, f"expected a positive finite number, got {v!r}")
        s0, s1 = self.song_seconds
        if not (4.0 <= s0 <= s1 <= 600.0):
            raise bad("song_seconds", f"expected 4 <= min <= max <= 600 seconds, got {self.song_seconds!r}")
        if not (isinstance(self.skill_tail, (int, float)) and math.isfinite(self.skill_tail) and self.skill_tail >= 0):
            raise bad("skill_tail", f"expected a finite number >= 0, got {self.skill_tail!r}")
        if self.rate != 60.0:
            raise bad("rate", f"trajectories are 60 Hz, got {self.rate!r}")
        return self

    def to_dict(self) -> dict:
        """The fields as a dict; skill_tail only when set, so a default world's recorded config (build state,
        manifest) stays what it was before the field existed."""
        d = asdict(self)
        if not d["skill_tail"]:
            del d["skill_tail"]
        return d


SCALES = {
    # micro: the smallest world every command runs on end to end (world, fit, train-generator --preset micro,
    # generate, report, playtest) — a few seconds on 2 idle cores (benchmarks/RESULTS.md). 30 songs, 60 players,
    # ≈ 500 plays: the paper split's held-out players × held-out maps are non-empty for world seeds 0-2 and split
    # seeds 0-1, which 20 songs × 40 players (≈ 250 plays) missed for world seed 2 and 12 × 24 always did
    # (the old micro, 6 songs × 12 players, 46 plays, was too small for the paper split)
    "micro": WorldConfig(
        scale="micro",
        n_songs=30,
        n_players=60,
        plays_per_player_median=8.0,
        plays_per_player_sigma=0.3,
        max_plays_per_player=20,
        song_seconds=(8.0, 12.0),
        maps_per_chunk=5,
    ),
    "tiny": WorldConfig(scale="tiny"),
    "small": WorldConfig(scale="small", n_songs=7000, n_players=20000),  # ≈ 5× tiny
    # paper: the paper's holdout scale (≈ 8.5 k held-out maps, ≈ 7 k held-out players); GPU machines
    "paper": WorldConfig(
        scale="paper",
        n_songs=28300,
        diffs_per_song=(2, 4),
        n_players=70000,
        plays_per_player_median=14.0,
        plays_per_player_sigma=0.9,
        popularity_sigma=1.0,
        song_seconds=(60.0, 240.0),
        maps_per_chunk=64,
    ),
}


def preset(scale: str, **overrides) -> WorldConfig:
    """The named scale, optionally with fields overridden; validated."""
    if scale not in SCALES:
        raise WorldError(f"unknown scale {scale!r}; expected one of {', '.join(SCALES)}", field="scale")
    known = {f.name for f in fields(WorldConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise WorldError(f"unknown world parameter(s) {', '.join(unknown)}", field="config")
    return replace(SCALES[scale], **overrides).validate()
