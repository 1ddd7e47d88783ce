"""Real leaderboards (issue 24): score tables + map files [+ per-note outcomes] in (``psp ingest --scores``),
a world exported as such a leaderboard out (for benchmarks and round-trip tests)."""
