"""Ray without a shared disk: on a local cluster (`ray start --head`), with a `file://`
remote, every worker runs in its own scratch folder, pulls what its run consumes and pushes
the run; the driver pulls each finished run before the report's after hook reads it. An
audit hook in the workers fails the test on any open under the driver's results folder."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from cli_helpers import REPO  # noqa: E402
from pipeline.engine import cache  # noqa: E402
from pipeline.engine.remote import open_remote  # noqa: E402

# sitecustomize.py on the workers' PYTHONPATH: every open under FORBIDDEN is written down and
# refused, so the run fails too
AUDIT_HOOK = """
import os, sys
forbidden = os.environ.get("REMOTE_TEST_FORBIDDEN")
if forbidden:
    with open(os.environ["REMOTE_TEST_OPENED"] + ".hooked", "a") as f:
        f.write(" ".join(sys.argv[:1]) + "\\n")

    def hook(event, args):
        if event != "open" or not args or not isinstance(args[0], (str, bytes, os.PathLike)):
            return
        path = os.path.abspath(os.fsdecode(args[0]))
        if path == forbidden or path.startswith(forbidden + os.sep):
            with open(os.environ["REMOTE_TEST_OPENED"], "a") as f:
                f.write(path + "\\n")
            raise PermissionError(f"a worker opened {path}, under the driver's results folder")
    sys.addaudithook(hook)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster(tmp_path):
    """A one-node cluster of 2 CPUs whose workers audit their opens; stopped by pid."""
    hooks = tmp_path / "hooks"
    hooks.mkdir()
    (hooks / "sitecustomize.py").write_text(AUDIT_HOOK)
    driver = (tmp_path / "driver").resolve()
    port = _free_port()
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(hooks), str(REPO)]),
        "REMOTE_TEST_FORBIDDEN": str(driver),
        "REMOTE_TEST_OPENED": str(tmp_path / "opened.txt"),
        "PIPELINE_SCRATCH": str(tmp_path / "scratch"),
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_MODE": "disabled",  # a loopback cluster of this test's own: no token
    }
    ray_tmp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # its socket paths must stay under 108 bytes
    ray_cli = [str(Path(sys.executable).parent / "ray")]  # the venv's own `ray` command
    head = subprocess.Popen(
        [*ray_cli, "start", "--head", "--block", "--num-cpus=2", f"--port={port}", "--node-ip-address=127.0.0.1"]
        + ["--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={ray_tmp}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the teardown ends it and nothing else
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            assert head.poll() is None and time.monotonic() < deadline, "ray start --head did not come up"
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        yield f"127.0.0.1:{port}", driver, tmp_path / "opened.txt", tmp_path / "scratch"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)  # ray start --block stops what it started
        with contextlib.suppress(subprocess.TimeoutExpired):
            head.wait(3)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGKILL)
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_ray_workers_run_in_scratch_folders_and_never_open_the_drivers_results(
    tmp_path, ray_cluster, toy_reproduce, outputs
):
    address, driver, opened, scratch = ray_cluster
    summary, plan, _ = toy_reproduce(tmp_path / "local", overrides={"seeds": 1})
    assert summary.ok

    url = f"file://{tmp_path / 'remote'}"
    # the driver as a user runs it: a process of its own (Ray reads its auth mode on import)
    res = subprocess.run(
        [sys.executable, "-m", "pipeline", "reproduce", "--profile", "smoke", "--stages-module", "pipeline.engine.toy"]
        + [
            "--set",
            "seeds=1",
            "--executor",
            "ray",
            "--ray-address",
            address,
            "--remote",
            url,
            "--results",
            str(driver),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO), "RAY_AUTH_MODE": "disabled"},
    )
    assert not opened.exists(), opened.read_text()
    assert "default_worker.py" in Path(f"{opened}.hooked").read_text()  # the workers did audit
    assert res.returncode == 0, res.stderr
    assert "6 runs, 0 already done, 6 run now" in res.stderr
    assert outputs(driver, plan) == outputs(tmp_path / "local", plan)
    report = Path("toy") / "report.json"
    assert (driver / report).read_bytes() == (tmp_path / "local" / report).read_bytes()
    rem = open_remote(url)
    for key in plan.runs:  # each ran in a scratch folder and went through the remote
        assert cache.inspect(cache.run_dir(scratch, key), key).state == "done"
        assert rem.pointer(key) is not None
