"""The foundation every layer stands on, with no knowledge of the scenario.

- `errors`: `UserError` / `ConfigError`, the one-line `error:` of every command;
- `fields`: dataclass fields with declared bounds and their validation;
- `io`: atomic writes, hashes, folder locks, the timing columns left out of digests;
- `checkpoint`: torch checkpoints (weights only) and their integrity checks;
- `runfolder`: claiming a run folder that is ours, never deleting what is not;
- `finite`: a diverged run stops with `TrainingDiverged` instead of writing NaNs;
- `stores`: `$PIPELINE_POLICIES`, the folders the policy zoo searches first (torch-free).
"""
