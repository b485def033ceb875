"""Rerun recordings of episodes and training curves (DESIGN.md section 8)."""

from pipeline.record.episode import (
    EpisodeTrace,
    default_recording_id,
    episode_blueprint,
    label_path,
    make_policy,
    play_episode,
    policy_names,
    random_policy,
    scripted_policy,
    team_path,
    write_curves,
    write_recording,
)
from pipeline.record.read import entity_paths, rows_per_entity

__all__ = [
    "EpisodeTrace",
    "default_recording_id",
    "entity_paths",
    "episode_blueprint",
    "label_path",
    "make_policy",
    "play_episode",
    "policy_names",
    "random_policy",
    "rows_per_entity",
    "scripted_policy",
    "team_path",
    "write_curves",
    "write_recording",
]
