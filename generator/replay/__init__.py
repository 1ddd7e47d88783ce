"""generator.replay: read BSOR/XROR replays into ``Recording``; resample, normalise, featurise.

rec = load_recording("play.bsor")        # or read_bsor / read_xror
rec60 = resample(rec, 60.0)              # fixed grid, slerp rotations
recn = normalise(rec60)                  # height 1.5044 m, x/z centred (undo: denormalise)
X = pose_features(recn)                  # (F, 27)
"""

from generator.replay.bsor_reader import read_bsor
from generator.replay.features import FEATURE_DIM, matrix_from_6d, pose_features, quat_to_matrix
from generator.replay.load import load_recording
from generator.replay.normalise import TARGET_HEIGHT, denormalise, normalise
from generator.replay.resample import resample, slerp
from generator.replay.types import DEVICES, EVENT_BAD, EVENT_BOMB, EVENT_GOOD, EVENT_MISS, NoteEvents, Recording
from generator.replay.xror_reader import read_xror

__all__ = [
    "read_bsor",
    "read_xror",
    "load_recording",
    "resample",
    "slerp",
    "normalise",
    "denormalise",
    "pose_features",
    "quat_to_matrix",
    "matrix_from_6d",
    "FEATURE_DIM",
    "TARGET_HEIGHT",
    "Recording",
    "NoteEvents",
    "DEVICES",
    "EVENT_GOOD",
    "EVENT_BAD",
    "EVENT_MISS",
    "EVENT_BOMB",
]
