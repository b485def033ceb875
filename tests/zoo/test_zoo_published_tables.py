"""`masking` and `crashes` on a clone without the cache (issue 35): they measure the published
policies of the profile instead, replayed against the final win rate each one's source
records, and print the table without writing over the published one."""

from __future__ import annotations

from cli_helpers import cli
from test_cli_errors import one_error_line


def test_masking_without_a_cache_measures_the_published_policies(published, tmp_path):
    policies, _ = published  # the store's tiny h-MADDPG, profile smoke, on $PIPELINE_POLICIES
    (tmp_path / "tables").mkdir()
    result = cli("masking", "--results", str(tmp_path), "--profile", "smoke")
    assert result.returncode == 0, result.stderr
    assert result.stderr == (
        f"{tmp_path / 'cache'} does not exist (the cache is not committed): measured from the 1 "
        "published policies of profile smoke instead; nothing written\n"
    )
    assert "default" in result.stdout and "2v2" in result.stdout
    assert list((tmp_path / "tables").iterdir()) == []  # printed, not published


def test_crashes_without_a_cache_or_a_published_policy_with_obstacles(published, tmp_path):
    line = one_error_line(cli("crashes", "--results", str(tmp_path), "--profile", "smoke"))
    assert line.startswith(f"error: {tmp_path / 'cache'} does not exist (the cache is not committed), and no published")
