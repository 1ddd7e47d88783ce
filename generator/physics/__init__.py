"""Physics-tracked play: a MuJoCo body follows 3p motion (body.py, track.py) and is rescored (play.py)."""
