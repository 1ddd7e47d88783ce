"""Real data in: replays (BSOR/XROR) and maps (folders, BeatSaver zips) → a play store (``psp ingest``)."""
