"""Analyses of finished runs and of the code's speed, read from the run cache.

- `finals`: final win rates of every run, and `finals --check` (reruns against published rows);
- `replay`: a run's final weights played again on its evaluation episodes;
- `crashes`, `masking`: how red UAVs are lost with obstacles, and how often h-MADDPG wants an
  unavailable macro;
- `bench`, `throughput`: simulator and training throughput, measured side by side.

Pure functions: their commands (options, checks, printing) are in `pipeline.cli`.
"""
