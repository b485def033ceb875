"""Your own runs as policies (issue 35): a run you trained is played, recorded and flown as the
enemy by its folder, an export of it by its folder or file, a published policy by its hash or
a prefix of 8 hex digits; a name that is none of these is refused in one line that lists the
forms and the scripted teams."""

from __future__ import annotations

import json

import pytest
from cli_helpers import REPO, cli
from test_cli_errors import TRAIN, one_error_line

from pipeline import zoo
from pipeline.core.errors import UserError

PUBLISHED = REPO / "results" / "policies" / "train_high" / "hmaddpg_3v3_s0"  # 3v3, as TRAIN's run
PUBLISHED_SHA = "c80555c6ec8eaa2c2a6d4e61b74f452254d52635ac53f578493689e72573c4d9"


@pytest.fixture(scope="module")
def fresh_run(tmp_path_factory):
    """A run folder as `train --out` leaves it: final.pt, no policy file."""
    out = tmp_path_factory.mktemp("runs") / "m3"
    assert cli(*TRAIN, "--out", str(out)).returncode == 0
    return out


def play(*argv: str) -> str:
    result = cli("play", "--episodes", "3", *argv)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_play_a_fresh_run_folder(fresh_run):
    before = sorted(fresh_run.rglob("*"))
    line = play("--policy", str(fresh_run), "--enemy", "pursuit")
    assert line.startswith("maddpg_3v3_s0 vs pursuit (3v3, 3 episodes")
    assert play("--policy", str(fresh_run / "final.pt"), "--enemy", "pursuit") == line
    assert sorted(fresh_run.rglob("*")) == before  # nothing written into the run


def test_export_writes_the_policy_play_flies(fresh_run, tmp_path):
    result = cli("export", str(fresh_run), "--out", str(tmp_path / "p"))
    assert result.returncode == 0, result.stderr
    sha = zoo.load_policy(tmp_path / "p").sha256
    assert result.stdout.startswith(f"wrote {tmp_path / 'p' / 'policy.pt'}: policy:{sha}")
    assert zoo.load_policy(fresh_run).sha256 == sha  # the run folder flies the same file
    run_line = play("--policy", str(fresh_run), "--enemy", "flank")
    assert play("--policy", str(tmp_path / "p"), "--enemy", "flank") == run_line
    assert play("--policy", str(tmp_path / "p" / "policy.pt"), "--enemy", "flank") == run_line
    before = (tmp_path / "p" / "policy.pt").read_bytes()
    line = one_error_line(cli("export", str(fresh_run), "--out", str(tmp_path / "p")))
    assert line == f"error: --out {tmp_path / 'p'}: already holds a policy.pt; give another --out"
    assert (tmp_path / "p" / "policy.pt").read_bytes() == before


def test_export_of_what_is_no_finished_run(tmp_path):
    assert one_error_line(cli("export", str(tmp_path / "nope"))) == f"error: {tmp_path / 'nope'} does not exist"
    line = one_error_line(cli("export", str(tmp_path)))
    assert line == f"error: {tmp_path} holds no final.pt (not a finished run)"


def test_enemy_by_policy_folder_by_prefix_and_by_run_folder(fresh_run):
    by_folder = play("--policy", str(fresh_run), "--enemy", str(PUBLISHED), "--seed", "5")
    by_prefix = play("--policy", str(fresh_run), "--enemy", PUBLISHED_SHA[:8], "--seed", "5")
    by_hash = play("--policy", str(fresh_run), "--enemy", f"policy:{PUBLISHED_SHA[:8]}", "--seed", "5")
    assert by_folder.split(" vs ")[1].split(" (")[1] == by_prefix.split(" (")[1] == by_hash.split(" (")[1]
    # the published h-MADDPG as red against your own run as blue
    assert play("--policy", PUBLISHED_SHA[:12], "--enemy", str(fresh_run)).startswith("hmaddpg_3v3_s0 vs ")
    # and your run inside a mix
    assert play("--policy", str(fresh_run), "--enemy", f"mix:heuristic+{fresh_run}*2")


def test_load_policy_takes_every_form(fresh_run):
    assert zoo.load_policy(f"policy:{PUBLISHED_SHA[:8]}").sha256 == PUBLISHED_SHA
    assert zoo.load_policy(PUBLISHED_SHA[:10]).path == (PUBLISHED / "policy.pt").resolve()
    assert zoo.load_policy(fresh_run).name == "maddpg_3v3_s0"
    with pytest.raises(zoo.PolicyError, match=r"policy:<64 hex digits 0-9a-f> or a unique prefix of at least 8"):
        zoo.load_policy("policy:c805")
    with pytest.raises(zoo.PolicyError, match="no published policy's SHA-256 starts with 00000000"):
        zoo.load_policy("policy:00000000")
    with pytest.raises(zoo.PolicyError, match="no such file or folder; expected a finished run folder"):
        zoo.load_policy("results/runs/none_here")


@pytest.mark.parametrize(
    "argv, named",
    [
        (["record", "--policy", "pursuitt"], "--policy pursuitt: not a scripted team (evade, flank, heuristic"),
        (["play", "--policy", str(PUBLISHED), "--enemy", "flnk"], "--enemy flnk: not a scripted team (evade, flank,"),
        (["record", "--enemy", "mix:heuristic+pursut"], "--enemy mix member pursut: not a scripted team"),
        (["record", "--enemy", "mix:heuristic*0"], "--enemy mix member heuristic*0: its weight is a whole number"),
        (["play", "--policy", "policy:c805"], "--policy policy:c805: a policy is named by the SHA-256"),
        (["play", "--policy", "no/such/run"], "--policy no/such/run: no such file or folder; expected"),
    ],
)
def test_a_name_that_is_no_team_lists_what_is_taken(argv, named, tmp_path):
    line = one_error_line(cli(*argv, "--out", str(tmp_path / "x.rrd")) if argv[0] == "record" else cli(*argv))
    assert line.startswith(f"error: {named}"), line
    assert "mix:heuristic" not in line
    if "scripted team" in line:
        assert "pursuit, random, swarm)" in line
        assert "a finished run folder" in line and "policy:<sha256>" in line
    assert not (tmp_path / "x.rrd").exists()


def test_train_opponents_name_a_bad_mix_member_alone_and_take_your_runs(fresh_run, tmp_path):
    line = one_error_line(cli(*TRAIN, "--opponents", "mix:heuristic+pursut", "--out", str(tmp_path / "r")))
    assert line.startswith("error: --opponents mix member pursut: not a scripted team (evade, flank, heuristic")
    assert not (tmp_path / "r").exists()
    result = cli(*TRAIN, "--opponents", f"mix:pursuit+{fresh_run}", "--out", str(tmp_path / "r"))
    assert result.returncode == 0, result.stderr
    sha = zoo.load_policy(fresh_run).sha256
    assert json.loads((tmp_path / "r" / "config.json").read_text())["env"]["enemy"] == f"mix:pursuit+policy:{sha}"


def test_evaluate_names_episodes():
    policy = zoo.load_policy(PUBLISHED)
    with pytest.raises(UserError, match="^episodes must be a positive integer, got 0$"):
        policy.evaluate(policy.config.env, episodes=0, seed=0)
