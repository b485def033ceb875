"""`python -m pipeline record` as a newcomer meets it (issue 35): a scale it cannot fly is
refused, the default file names both teams, and a recording is never overwritten unasked."""

from __future__ import annotations

from pathlib import Path

from cli_helpers import cli
from test_cli_errors import one_error_line
from test_cli_policies import fresh_run  # noqa: F401  (the fixture)


def test_scale_zero_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = one_error_line(cli("record", "--scale", "0"))
    assert line == "error: --scale 0: must be in [1, 1000]"  # the flag names the value, in the user's words
    assert list(tmp_path.iterdir()) == []


def test_two_enemies_make_two_files_and_neither_is_overwritten(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for enemy in ("flank", "pursuit"):
        result = cli("record", "--scale", "2", "--policy", "hold", "--enemy", enemy)
        assert result.returncode == 0, result.stderr
    folder = Path("results/recordings/cli")
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["hold_vs_flank_2v2_seed0_arena0.rrd", "hold_vs_pursuit_2v2_seed0_arena0.rrd"]
    first = folder / names[0]
    before = first.read_bytes()
    line = one_error_line(cli("record", "--scale", "2", "--policy", "hold", "--enemy", "flank"))
    assert line == f"error: --out {first}: exists; --force overwrites it, or give another --out"
    assert first.read_bytes() == before
    assert cli("record", "--scale", "2", "--policy", "hold", "--enemy", "flank", "--force").returncode == 0


def test_a_policy_is_named_once_with_its_scale(fresh_run, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.chdir(tmp_path)
    result = cli("record", "--policy", str(fresh_run), "--enemy", "mix:heuristic+pursuit*2", "--obstacles")
    assert result.returncode == 0, result.stderr
    [out] = Path("results/recordings/cli").iterdir()
    assert out.name == "maddpg_s0_vs_mix-heuristic+pursuitx2_3v3_obstacles_seed0_arena0.rrd"
    # flown where it was not trained: one warning line
    assert (
        result.stderr == "warning: red policy maddpg_3v3_s0 was trained without obstacles; here it flies among them\n"
    )
    line = one_error_line(cli("record", "--policy", str(fresh_run), "--scale", "5"))
    assert line == "error: --scale 5: policy maddpg_3v3_s0 was trained at scale 3 and flies only there"


def test_a_blue_policy_among_obstacles_it_never_saw_is_warned_of(fresh_run, tmp_path):  # noqa: F811
    result = cli(
        "record", "--policy", "pursuit", "--obstacles", "--enemy", str(fresh_run), "--out", str(tmp_path / "x.rrd")
    )
    assert result.returncode == 0, result.stderr
    assert (
        result.stderr == "warning: blue policy maddpg_3v3_s0 was trained without obstacles; here it flies among them\n"
    )
