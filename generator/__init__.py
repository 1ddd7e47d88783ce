"""generator: turns Beat Saber maps and 3-point motion into score rows.

Rooms: ``beatmap`` (map folders → Beatmap), ``replay`` (BSOR/XROR → Recording),
``torchsaber`` (batched scoring simulator), ``world`` (the synthetic Beat Saber world).
This package imports neither ``psp`` nor ``reports``.
"""

import os

__version__ = "0.1.0"

# torch's intra-op threads are OpenMP's; by default a thread that finishes its share spins for the others. When
# another process holds a core that spinning is all the waiting thread does: under load (load average 13-15 on 2 cores)
# a 2-thread cpu-preset train step burned 5.6 s of CPU and took 18.7 s, against 0.7 s and 2.4 s with passive
# waiting (benchmarks/train_step.py). Read by OpenMP when torch loads, so it takes effect only where this package
# is imported before torch (the `psp` command is); a value already set is kept. Never changes a result.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
