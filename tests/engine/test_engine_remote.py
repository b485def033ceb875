"""A remote cache (pipeline/engine/remote.py) against a real S3 endpoint (moto's server on
127.0.0.1, spoken to by s3fs over HTTP) and a `file://` folder: the toy graph pushed from one
results folder and run from an empty one trains nothing and writes the same bytes; a tampered
object is refused and retrained; a push killed halfway leaves nothing done; two pushes of one
key race without corrupting it; policy files travel by SHA-256."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from cli_helpers import REPO, cli
from pipeline.engine import cache, remote
from pipeline.engine.remote import Refused, open_remote, redact, redact_command

# one seed: 6 runs (2 roots, 1 more of the sweep, 2 consumers, the report) and the report's table
TOY = ["--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--set", "seeds=1"]


@pytest.fixture(scope="module")
def s3_endpoint():
    moto_server = pytest.importorskip("moto.server")
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    yield f"http://{host}:{port}"
    server.stop()


@pytest.fixture(params=["file", "s3"])
def remote_url(request, tmp_path, monkeypatch):
    if request.param == "file":
        return f"file://{tmp_path / 'remote'}"
    endpoint = request.getfixturevalue("s3_endpoint")
    # credentials from the environment only, as a user's would be
    for name, value in {
        "AWS_ENDPOINT_URL_S3": endpoint,
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_CONFIG_FILE": str(tmp_path / "no-aws-config"),
        "AWS_SHARED_CREDENTIALS_FILE": str(tmp_path / "no-aws-credentials"),
    }.items():
        monkeypatch.setenv(name, value)
    import s3fs

    bucket = f"cache-{uuid.uuid4().hex[:8]}"
    s3fs.S3FileSystem(skip_instance_cache=True).mkdir(bucket)
    return f"s3://{bucket}/h-maddpg"


def reproduce(results: Path, *extra: str):
    return cli("reproduce", *TOY, "--results", str(results), "--jobs", "2", *extra)


def files(results: Path) -> dict[str, bytes]:
    """Every output and table of a toy results folder (timings and logs left out)."""
    out = {}
    for path in sorted(results.rglob("*")):
        rel = path.relative_to(results).as_posix()
        if path.is_file() and (
            rel.startswith("toy/") or (rel.startswith("cache/") and path.name in ("result.json", "curve.csv"))
        ):
            out[rel] = path.read_bytes()
    return out


def keys(results: Path) -> list[str]:
    return sorted(p.name for p in cache.cache_root(results).iterdir() if p.is_dir() and not p.name.startswith("."))


def test_a_pushed_graph_runs_from_an_empty_folder_without_training(tmp_path, remote_url, monkeypatch):
    first, second = tmp_path / "first", tmp_path / "second"
    # the command line spec.json records, as a user with a secret in the URL would type it
    monkeypatch.setattr(
        sys, "argv", ["pipeline", "reproduce", "--remote", "s3://key:secret@bucket/p?X-Amz-Signature=s"]
    )
    res = reproduce(first, "--remote", remote_url)  # trains the 6 runs, pushes each
    assert res.returncode == 0, res.stderr
    res = reproduce(second, "--remote", remote_url)
    assert res.returncode == 0, res.stderr
    assert "pulled 6 done run(s)" in res.stderr and "6 runs, 6 already done, 0 run now" in res.stderr
    assert files(second) == files(first) and (second / "toy" / "report.json").exists()
    for key in keys(second):  # the very runs, their DONE and spec.json included
        for name in (cache.DONE, cache.SPEC):
            assert (cache.run_dir(second, key) / name).read_bytes() == (cache.run_dir(first, key) / name).read_bytes()
    spec = json.loads((cache.run_dir(first, keys(first)[0]) / cache.SPEC).read_text())
    assert spec["command"] == "python -m pipeline reproduce --remote s3://bucket/p"
    res = cli("push", "--remote", remote_url, "--results", str(second))
    assert res.returncode == 0 and "0 run(s) uploaded" in res.stdout and "6 already there" in res.stdout


def test_a_tampered_remote_object_is_refused_and_retrained(tmp_path, remote_url):
    first, second, third = tmp_path / "first", tmp_path / "second", tmp_path / "third"
    assert reproduce(first).returncode == 0
    assert cli("push", "--remote", remote_url, "--results", str(first)).returncode == 0
    rem = open_remote(remote_url)
    key = keys(first)[0]
    pointer = rem.pointer(key)
    target = rem.path(remote.RUNS, key, pointer["upload"], "result.json")
    rem.fs.pipe_file(target, rem.fs.cat_file(target).replace(b"0", b"1"))

    res = reproduce(second, "--remote", remote_url)
    assert res.returncode == 0, res.stderr
    assert f"{key}/result.json does not match its checksum" in res.stderr and "it will be trained" in res.stderr
    assert "6 runs, 5 already done, 1 run now" in res.stderr and res.stderr.count("it will be trained") == 1
    refused = second / cache.QUARANTINE_DIR / f"{key}-1"
    assert not (second / cache.QUARANTINE_DIR / f"{key}-2").exists()  # refused once, downloaded once
    assert (refused / "result.json").read_bytes() != (cache.run_dir(first, key) / "result.json").read_bytes()
    assert files(second) == files(first)
    # the retrained run was pushed over it: a third folder pulls everything
    res = reproduce(third, "--remote", remote_url)
    assert res.returncode == 0 and "6 already done, 0 run now" in res.stderr and "refused" not in res.stderr


# Patched into a pushing process: after the first object of the first run, say so and hang.
HANG_AFTER_FIRST_PUT = """
import sys, time
from pathlib import Path
from pipeline.engine import remote
put = remote.Remote._put
def slow(self, data, dest):
    put(self, data, dest)
    Path(sys.argv[1]).touch()
    time.sleep(120)
remote.Remote._put = slow
from pipeline.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_a_push_killed_halfway_leaves_no_entry_that_counts_as_done(tmp_path, remote_url, toy_reproduce):
    first, marker = tmp_path / "first", tmp_path / "uploading"
    summary, plan, _ = toy_reproduce(first, select=["roots"], overrides={"seeds": 1})
    assert summary.ok
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            HANG_AFTER_FIRST_PUT,
            str(marker),
            "push",
            "--remote",
            remote_url,
            "--results",
            str(first),
        ],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    rem = open_remote(remote_url)
    assert any(rem.fs.find(rem.root))  # the upload had begun
    assert all(rem.pointer(key) is None for key in plan.runs)
    res = cli("pull", *TOY, "--stages", "roots", "--remote", remote_url, "--results", str(tmp_path / "second"))
    assert res.returncode == 0 and "0 pulled" in res.stdout
    # pushed again, whole: it counts
    assert cli("push", "--remote", remote_url, "--results", str(first)).returncode == 0
    res = cli("pull", *TOY, "--stages", "roots", "--remote", remote_url, "--results", str(tmp_path / "second"))
    assert res.returncode == 0 and "2 pulled" in res.stdout


def test_two_pushes_of_one_key_race_without_corrupting_it(tmp_path, remote_url, toy_reproduce):
    only = ["roots/count_x1_s0"]
    (a, plan, _), (b, _, _) = toy_reproduce(tmp_path / "a", only=only), toy_reproduce(tmp_path / "b", only=only)
    assert a.ok and b.ok
    (key,) = plan.runs
    done_a, done_b = (cache.run_dir(tmp_path / x, key) / cache.DONE for x in "ab")
    # two entries of one key that a reader can tell apart: their run times, which may round the same
    manifest = json.loads(done_b.read_text())
    manifest["seconds"] = float(manifest["seconds"]) + 1.0
    done_b.write_text(json.dumps(manifest, indent=1) + "\n")
    assert done_a.read_bytes() != done_b.read_bytes()
    assert (
        cache.inspect(cache.run_dir(tmp_path / "b", key), key).state == "done"
    )  # the timing is not part of the digest
    first, second = open_remote(remote_url), open_remote(remote_url)
    b_done = threading.Event()
    put = first._put

    def interleaved(data, dest):  # the first push stops after one file until the second is done
        put(data, dest)
        b_done.wait(30)

    first._put = interleaved  # type: ignore[method-assign]
    pusher = threading.Thread(target=first.push_run, args=(cache.run_dir(tmp_path / "a", key), key))
    pusher.start()
    time.sleep(0.2)
    assert second.push_run(cache.run_dir(tmp_path / "b", key), key)
    assert open_remote(remote_url).pointer(key)["files"][cache.DONE]["sha256"] == remote.sha256_bytes(
        done_b.read_bytes()
    )
    b_done.set()
    pusher.join(30)
    reader = open_remote(remote_url)
    assert reader.pull_run(key, tmp_path / "c")  # checked file by file: whole
    assert (cache.run_dir(tmp_path / "c", key) / cache.DONE).read_bytes() == done_a.read_bytes()  # the last pointer
    assert cache.inspect(cache.run_dir(tmp_path / "c", key), key).state == "done"


def test_policy_files_travel_by_sha256(tmp_path, remote_url):
    from pipeline.engine.worker import _policy_store, _pull_policies
    from pipeline.zoo import find_policy, find_skills, policy

    entry = next(e for e in policy.catalog_of(policy.REPO_STORE) if e.skills_sha256)
    home = tmp_path / "home"  # a store of one published h-MADDPG policy and its skills
    (home / "run").mkdir(parents=True)
    (home / "skills").mkdir()
    shutil.copy(entry.path, home / "run" / "policy.pt")
    shutil.copy(find_skills(entry.skills_sha256), home / "skills")
    rem = open_remote(remote_url)
    assert rem.push_policies([home]) == 2
    assert rem.push_policies([home]) == 0  # held already
    config = {"red": {"policy": entry.sha256}, "opponents": [{"enemy": f"policy:{entry.sha256}"}]}
    assert remote.named_hashes(config) == [entry.sha256]
    store = tmp_path / "scratch" / "policies"
    assert _pull_policies(rem, config, store) == store  # the policy, and the skills it flies
    with _policy_store(store):
        assert find_policy(entry.sha256) == store / entry.sha256 / "policy.pt"
        assert find_skills(entry.skills_sha256) == store / "skills" / f"{entry.skills_sha256}.pt"
    assert (store / entry.sha256 / "policy.pt").read_bytes() == entry.path.read_bytes()
    rem.fs.pipe_file(rem.path(remote.POLICIES, entry.sha256, "policy.pt"), b"not the policy")
    with pytest.raises(Refused, match="does not hash to its name"):
        rem.pull_policies([entry.sha256], tmp_path / "elsewhere")
    assert not list((tmp_path / "elsewhere").rglob("*.pt"))


def test_urls_are_redacted():
    assert redact("s3://AKIA:secret@bucket/prefix?X-Amz-Signature=abc#x") == "s3://bucket/prefix"
    assert redact("file:///srv/cache") == "file:///srv/cache"
    assert redact_command(["--remote", "s3://u:p@b/p?t=1", "--remote=sftp://me@host/x", "--jobs", "2"]) == [
        "--remote",
        "s3://b/p",
        "--remote=sftp://host/x",
        "--jobs",
        "2",
    ]


@pytest.mark.parametrize(
    "url, message",
    [
        ("nosuch://bucket/x", "--remote nosuch://bucket/x: unknown URL scheme 'nosuch'"),
        ("file://{tmp}/a-file/cache", "is a file, not a folder"),
    ],
)
def test_a_bad_remote_is_one_error_line_before_anything_is_written(tmp_path, url, message):
    (tmp_path / "a-file").write_text("x")
    results = tmp_path / "results"
    res = reproduce(results, "--remote", url.format(tmp=tmp_path))
    assert res.returncode == 2 and message in res.stderr
    assert res.stderr.count("error:") == 1 and not results.exists()


def test_an_unreachable_or_missing_s3_remote_is_one_error_line(tmp_path, monkeypatch, s3_endpoint):
    for name, value in {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing"}.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv("AWS_MAX_ATTEMPTS", "1")  # botocore's retries would take ~15 s to give up
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
    for endpoint, message in (
        (f"http://127.0.0.1:{closed}", "--remote s3://bucket/cache is unreachable: EndpointConnectionError"),
        (s3_endpoint, "--remote s3://no-such-bucket/cache: no such bucket or folder"),
    ):
        monkeypatch.setenv("AWS_ENDPOINT_URL_S3", endpoint)
        results = tmp_path / "results"
        url = "s3://no-such-bucket/cache" if endpoint == s3_endpoint else "s3://bucket/cache"
        res = reproduce(results, "--remote", url)
        assert res.returncode == 2 and message in res.stderr, res.stderr
        assert res.stderr.count("error:") == 1 and not results.exists()


def policy_run(config: dict, seed: int, ctx) -> None:
    """Where the zoo finds the policy file the config names, and its SHA-256."""
    from pipeline.core.io import sha256_file
    from pipeline.zoo import find_policy

    path = find_policy(config["red"]["policy"])
    cache.write_atomic(ctx.run_dir / "found.json", json.dumps({"path": str(path), "sha256": sha256_file(path)}))


def test_a_worker_in_a_scratch_folder_pulls_the_policy_files_its_run_names(tmp_path, toy_reproduce):
    from pipeline.engine import Stage
    from pipeline.engine.executors import LocalExecutor, RemoteExecutor
    from pipeline.zoo import policy

    entry = policy.catalog_of(policy.REPO_STORE)[0]
    stage = Stage(
        "plays", "1", lambda p: [stage.run("red", "test_engine_remote:policy_run", {"red": {"policy": entry.sha256}})]
    )
    rem, scratch = open_remote(f"file://{tmp_path / 'remote'}"), tmp_path / "scratch"
    summary, plan, err = toy_reproduce(
        tmp_path / "driver",
        stages=[stage],
        jobs=1,
        executor=lambda: RemoteExecutor(LocalExecutor(1), rem, scratch=True, scratch_dir=str(scratch)),
    )
    assert summary.ok, err
    (key,) = plan.runs
    found = json.loads((cache.run_dir(tmp_path / "driver", key) / "found.json").read_text())
    # the driver pushed its stores' files; the worker pulled this one into its scratch store
    assert found == {"path": str(scratch.resolve() / "policies" / entry.sha256 / "policy.pt"), "sha256": entry.sha256}


def test_the_executor_pulls_a_run_the_remote_holds_instead_of_sending_it(tmp_path, toy_reproduce, snapshot):
    from pipeline.engine.executors import LocalExecutor, RemoteExecutor

    rem = open_remote(f"file://{tmp_path / 'remote'}")
    summary, plan, _ = toy_reproduce(tmp_path / "first", overrides={"seeds": 1})
    assert summary.ok and all(rem.push_run(cache.run_dir(tmp_path / "first", k), k) for k in plan.runs)
    # no sync.pull_plan first, as for a stage planned in a later round
    summary, _, err = toy_reproduce(
        tmp_path / "second", overrides={"seeds": 1}, executor=lambda: RemoteExecutor(LocalExecutor(1), rem)
    )
    assert summary.ok, err
    assert len(summary.ran) == len(plan.runs) and all(r.seconds == 0.0 for r in summary.ran)
    pulled = {rel: entry[2] for rel, entry in snapshot(tmp_path / "second" / "cache").items() if ".lock" not in rel}
    assert pulled == {
        rel: entry[2] for rel, entry in snapshot(tmp_path / "first" / "cache").items() if ".lock" not in rel
    }
