"""A remote cache over fsspec: done runs and policy files shared between machines.

    <url>/runs/<key>/<upload>/     one upload of a done run: DONE, its outputs, spec.json,
                                   run.log, progress.json
    <url>/runs/<key>/DONE          the pointer, written last: {"key", "upload", "files"}, the
                                   size and sha256 of every file of that upload
    <url>/policies/<sha256>/policy.pt | skills.pt
                                   a policy or skills file, named by the SHA-256 of its bytes

Any fsspec URL works (`file:///srv/cache`, `s3://bucket/prefix` through s3fs, others by their
plugins); credentials come only from the backend's usual places (for S3 the AWS environment,
AWS_ENDPOINT_URL_S3 included, and its config files), never from the engine. Logs, errors and
spec.json name a remote only as `redact(url)`.

Every push goes to an upload prefix of its own and the pointer is written after its last
file, so a push killed halfway leaves no pointer (or the previous one), and two machines
pushing one key each leave a complete upload: whichever pointer lands last names a whole
one. A pull downloads an upload into a staging folder, checks every file against the
pointer's sha256s and the outputs against the DONE's manifest (`cache.inspect`, the check a
local run gets), and only then renames it into `<results>/cache/<key>/`; a staging folder
that fails is moved to `<results>/quarantine/` like any corrupt run (`cache.quarantine`), and
the run is trained instead.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable
from urllib.parse import urlsplit, urlunsplit

from pipeline.core.errors import UserError
from pipeline.core.io import FolderBusy, folder_lock, sha256_file
from pipeline.core.stores import POLICY_FILE, SKILLS_DIR
from pipeline.engine import cache
from pipeline.engine.spec import canonical_json

RUNS, POLICIES = "runs", "policies"
POINTER_FORMAT = 1
STAGING_DIR = ".pull"  # <results>/.pull/<key>-<id>/: a pull being checked, never read as a run
CARRIED = (cache.SPEC, cache.LOG, cache.PROGRESS)  # besides DONE and the outputs: what status and readers use
POLICY_KINDS = ("policy.pt", "skills.pt")  # the remote name of a policy file and of a skills file
_SHA256 = re.compile(r"(?<![0-9a-f])[0-9a-f]{64}(?![0-9a-f])")
_UPLOAD = re.compile(r"[0-9]{8}T[0-9]{6}-[0-9a-f]{12}")  # <UTC time>-<random>: `push_run`


class RemoteError(UserError):
    """A remote that cannot be used: unknown scheme, unreachable, or an entry it refuses."""


class Refused(RemoteError):
    """A remote entry whose files fail their check: never blessed, the run is trained instead."""


def redact(url: str) -> str:
    """`url` without its userinfo, query string and fragment (what logs and spec.json show)."""
    if "://" not in url:
        return url
    parts = urlsplit(url)
    host = parts.netloc.rpartition("@")[2]
    return urlunsplit((parts.scheme, host, parts.path, "", ""))


def redact_command(argv: Iterable[str]) -> list[str]:
    """Each argument that holds a URL (`--remote URL`, `--remote=URL`) with it redacted."""
    out = []
    for arg in argv:
        flag, eq, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
        out.append(flag + eq + redact(value) if "://" in value else arg)
    return out


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def named_hashes(config: Any) -> list[str]:
    """The SHA-256s a run's config names (a policy, its skills, `policy:<sha256>` enemies):
    the policy files a worker without the driver's stores must pull."""
    return sorted(set(_SHA256.findall(canonical_json(config))))


def open_remote(url: str) -> "Remote":
    """The remote at `url`, checked to be reachable (a RemoteError naming it, redacted, if not)."""
    import fsspec  # imported here: a command without --remote never pays for it

    shown = redact(url)
    try:
        fs, root = fsspec.core.url_to_fs(url, skip_instance_cache=True)
    except ValueError as err:
        scheme = url.partition("://")[0] if "://" in url else "file"
        raise RemoteError(f"--remote {shown}: unknown URL scheme {scheme!r} ({err})") from None
    except ImportError as err:
        raise RemoteError(f"--remote {shown}: {err}") from None
    remote = Remote(url, shown, fs, root.rstrip("/"))
    remote.probe()
    return remote


@dataclass
class Remote:
    url: str  # as given: only the executor's job carries it, never a RunSpec
    shown: str  # redact(url)
    fs: Any  # an fsspec file system
    root: str
    refused: set[str] = field(default_factory=set)  # keys refused once: not downloaded again

    def path(self, *parts: str) -> str:
        return "/".join([self.root, *parts])

    def probe(self) -> None:
        """Refuse a remote whose nearest existing folder (an S3 bucket, a local directory)
        cannot be reached, or that does not exist at all."""
        path = self.root
        while True:
            try:
                info = self.fs.info(path)
            except (FileNotFoundError, NotADirectoryError):
                parent = self.fs._parent(path)
                if not parent or parent == path:
                    raise RemoteError(f"--remote {self.shown}: no such bucket or folder") from None
                path = parent
                continue
            except Exception as err:  # noqa: BLE001 - a backend raises its own kinds
                raise RemoteError(f"--remote {self.shown} is unreachable: {type(err).__name__}: {err}") from None
            if info.get("type") != "directory":
                raise RemoteError(f"--remote {self.shown}: {path} is a file, not a folder")
            return

    # ---- writing, so that a reader never sees a torn object ------------------------------

    def _local(self) -> bool:
        from fsspec.implementations.local import LocalFileSystem

        return isinstance(self.fs, LocalFileSystem)

    def _put(self, data: bytes | Path, dest: str) -> None:
        """One object: an S3 PUT is whole or absent; a local file goes through a rename."""
        if not self._local():
            if isinstance(data, Path):
                self.fs.put_file(str(data), dest)
            else:
                self.fs.pipe_file(dest, data)
            return
        target = Path(dest)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            shutil.copyfile(data, tmp)
        os.replace(tmp, target)

    def _get(self, src: str, dest: Path) -> None:
        dest.parent.mkdir(parents=True, exist_ok=True)
        self.fs.get_file(src, str(dest))

    # ---- runs ----------------------------------------------------------------------------

    def pointer(self, key: str) -> dict | None:
        """The remote's pointer of `key` (None if it has none; one that does not parse or
        names another key counts as none: it can only be retrained and pushed again)."""
        try:
            data = self.fs.cat_file(self.path(RUNS, key, cache.DONE))
        except FileNotFoundError:
            return None
        except Exception as err:  # noqa: BLE001
            raise RemoteError(f"remote {self.shown}: cannot read {key}: {type(err).__name__}: {err}") from None
        try:
            pointer = json.loads(data)
            ok = (
                pointer.get("key") == key
                and isinstance(pointer.get("files"), dict)
                and cache.DONE in pointer["files"]
                and bool(_UPLOAD.fullmatch(str(pointer.get("upload"))))
            )
        except (ValueError, AttributeError):
            ok = False
        return pointer if ok else None

    def push_run(self, rdir: Path, key: str) -> bool:
        """Upload the done run in `rdir` (checked first) unless the remote's pointer already
        names this very DONE; True if it uploaded. Holds the run folder's lock meanwhile, so
        no engine process reruns or moves it while its files are read."""
        try:
            with folder_lock(rdir):
                return self._push_run(rdir, key)
        except FolderBusy as err:
            raise RemoteError(f"cannot push {key}: another process is running it ({err})") from None

    def _push_run(self, rdir: Path, key: str) -> bool:
        state = cache.inspect(rdir, key)
        if state.state != "done":
            raise RemoteError(f"cannot push {key}: it is not done here ({state.reason})")
        done = (rdir / cache.DONE).read_bytes()
        current = self.pointer(key)
        if current is not None and current["files"].get(cache.DONE, {}).get("sha256") == sha256_bytes(done):
            return False
        files = {rel: {"size": e["size"], "sha256": e["sha256"]} for rel, e in state.done["files"].items()}  # type: ignore[index]
        for name in CARRIED:
            if (rdir / name).is_file():
                files[name] = {"size": (rdir / name).stat().st_size, "sha256": sha256_file(rdir / name)}
        files[cache.DONE] = {"size": len(done), "sha256": sha256_bytes(done)}
        upload = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{uuid.uuid4().hex[:12]}"
        for rel in sorted(set(files) - {cache.DONE}):
            self._put(rdir / rel, self.path(RUNS, key, upload, rel))
        self._put(done, self.path(RUNS, key, upload, cache.DONE))  # the same bytes that were hashed
        pointer = {"format": POINTER_FORMAT, "key": key, "upload": upload, "files": files}
        self._put((json.dumps(pointer, indent=1, sort_keys=True) + "\n").encode(), self.path(RUNS, key, cache.DONE))
        return True

    def pull_run(self, key: str, results: str | os.PathLike) -> bool:
        """Bring the remote's done run `key` into `<results>/cache/<key>/`, checked (module
        doc); False if the remote has none. A folder already there (partial, or corrupt) is
        moved to quarantine first, once the pulled one passed. Raises Refused (its staging
        folder quarantined) when a file fails its check, and then False for that key. The
        caller holds the results lock."""
        pointer = None if key in self.refused else self.pointer(key)
        if pointer is None:
            return False
        staging = Path(results) / STAGING_DIR / f"{key}-{uuid.uuid4().hex[:12]}"
        try:
            for rel, entry in sorted(pointer["files"].items()):
                if rel.startswith("/") or ".." in Path(rel).parts:
                    raise Refused(f"remote {self.shown}: {key} names a file outside its folder: {rel!r}")
                self._get(self.path(RUNS, key, pointer["upload"], rel), staging / rel)
                if sha256_file(staging / rel) != entry.get("sha256"):
                    raise Refused(f"remote {self.shown}: {key}/{rel} does not match its checksum")
            state = cache.inspect(staging, key)
            if state.state != "done":
                raise Refused(f"remote {self.shown}: {key} is {state.reason}")
        except Refused as err:
            self.refused.add(key)
            where = cache.quarantine(results, key, src=staging) if staging.exists() else None
            raise Refused(f"{err}; refused{f', moved to {where}' if where else ''}") from None
        except FileNotFoundError as err:  # an upload that lost a file: as good as tampered
            self.refused.add(key)
            where = cache.quarantine(results, key, src=staging) if staging.exists() else None
            raise Refused(
                f"remote {self.shown}: {key} lacks a file ({err}); refused{f', moved to {where}' if where else ''}"
            ) from None
        except Exception as err:  # noqa: BLE001 - the backend's own kinds: a lost connection
            if staging.exists():
                cache.quarantine(results, key, src=staging)
            raise RemoteError(f"remote {self.shown}: cannot pull {key}: {type(err).__name__}: {err}") from None
        dest = cache.run_dir(results, key)
        try:
            if dest.exists():
                cache.quarantine(results, key)
        except OSError as err:  # a process of its own runs it (train --out): not taken, left alone
            raise Refused(f"{dest} could not be moved aside for the pulled run: {err}") from None
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging, dest)
        return True

    def fetch_run(self, key: str, results: str | os.PathLike) -> None:
        """`<results>/cache/<key>/` as the remote's pointer names it: kept if it is done with
        that very DONE (a worker's scratch folder that already pulled it), else pulled. A
        RemoteError if the remote has no such run."""
        rdir = cache.run_dir(results, key)
        lock = Path(results) / STAGING_DIR / f"{key}.lock"
        lock.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            # the workers of one node share its scratch folder: one pulls, the others reuse it
            fcntl.flock(fd, fcntl.LOCK_EX)
            pointer = self.pointer(key)
            if pointer is None:
                raise RemoteError(f"remote {self.shown} has no done run {key}")
            state = cache.inspect(rdir, key)
            if state.state == "done" and sha256_file(rdir / cache.DONE) == pointer["files"][cache.DONE].get("sha256"):
                return
            self.pull_run(key, results)
        finally:
            os.close(fd)

    # ---- policy files --------------------------------------------------------------------

    def push_policies(self, stores: Iterable[Path]) -> int:
        """Upload every policy file (`policy.pt`) and skills file (`skills/<sha256>.pt`) of
        the stores that the remote lacks (or holds with another size: a torn upload); the
        number uploaded."""
        pushed, seen = 0, set()
        for kind, path in policy_files(stores):
            sha = sha256_file(path)
            if sha in seen:
                continue
            seen.add(sha)
            dest = self.path(POLICIES, sha, kind)
            try:
                if self.fs.info(dest)["size"] == path.stat().st_size:
                    continue
            except FileNotFoundError:
                pass
            self._put(path, dest)
            pushed += 1
        return pushed

    def pull_policies(self, hashes: Iterable[str], store: Path) -> list[str]:
        """Those of `hashes` that the remote holds, into the store folder `store` (a policy at
        `<sha256>/policy.pt`, a skills file at `skills/<sha256>.pt`, the zoo's layout), each
        checked against its name; the hashes pulled. A hash the remote lacks is skipped (the
        run may find it in a store of its own)."""
        pulled = []
        for sha in hashes:
            for kind in POLICY_KINDS:
                dest = store / sha / POLICY_FILE if kind == POLICY_KINDS[0] else store / SKILLS_DIR / f"{sha}.pt"
                if dest.is_file() and sha256_file(dest) == sha:
                    pulled.append(sha)
                    break
                tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex}.tmp")
                try:
                    self._get(self.path(POLICIES, sha, kind), tmp)
                except FileNotFoundError:
                    continue
                if sha256_file(tmp) != sha:
                    tmp.unlink()
                    raise Refused(f"remote {self.shown}: policy file {sha} ({kind}) does not hash to its name")
                os.replace(tmp, dest)
                pulled.append(sha)
                break
        return pulled


def policy_files(stores: Iterable[Path]) -> list[tuple[str, Path]]:
    """(remote kind, path) of every policy and skills file under the store folders."""
    out = []
    for store in dict.fromkeys(Path(s).resolve() for s in stores):  # a store named twice is read once
        if not store.is_dir():
            continue
        for path in sorted(store.rglob("*.pt")):
            if path.name == POLICY_FILE:
                out.append((POLICY_KINDS[0], path))
            elif path.parent.name == SKILLS_DIR and _SHA256.fullmatch(path.stem):
                out.append((POLICY_KINDS[1], path))
    return out
