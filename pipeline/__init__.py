"""h-MADDPG replication: UAV swarm confrontation simulator, learners and the staged pipeline."""

import os

# numpy's OpenBLAS starts one thread per core when it loads. The products numpy does here are
# small (the skills' layers, a few hundred rows by 128), and on a loaded machine its threads
# wait for each other: one low-level step of 64 10v10 arenas took 55 ms instead of 0.85 ms
# with another process on each core. One thread gives bit-identical results (OpenBLAS splits
# the output, not the sums), and it is what the pipeline's workers already use. Effective when
# pipeline is imported before numpy (`python -m pipeline ...`); a value already set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# torch's OpenMP pool likewise, for what runs in the command's own process (the replays of
# `crashes` and `masking`, evaluation, the figures): with another busy process on each core,
# `crashes` over the smoke results took 27 s with torch's default two threads and 14 s with
# one. Training and pretraining set their own count (`threads` in their configs), and the
# engine's workers one (pipeline.engine.worker.limit_threads). Effective when pipeline is
# imported before torch; a value already set is kept.
os.environ.setdefault("OMP_NUM_THREADS", "1")
