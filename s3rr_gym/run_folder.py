"""The run folder: the one writer and the one reader of a saved fit.

:meth:`S3RRResult.save`, ``s3rr-gym fit``, ``train``, ``evaluate`` and the benchmarks all
go through this module, so a folder saved from Python and one written by the CLI are the
same format::

    RUN/
      run.json          written last: format, package version, env id and kwargs, files,
                        the SHA-256 of every file (``sha256``) and of itself
      reward/           the LearnedReward (reward.safetensors + reward.json)
      dataset.npz       obs_i, acts_i, rews_i, terminal_i per trajectory, plus eta,
                        reference_return, true_return, source (one entry per trajectory)
      curve.json        the fitted degradation curve
      diagnostics.json  per-level stats, timings, AIRL stats, execution
      config.json       the settings of the fit (seed, airl, rollout, curve, regression,
                        degrader, env_kwargs, n_jobs, executor, torch_threads)
      report.json       what the fit did, readable without code (unless report=False)
      plots/            degradation curve and return scatter (needs matplotlib)
      tb/               TensorBoard logs (``s3rr-gym fit --tensorboard``)
      evaluation/       added later by ``s3rr-gym evaluate``

**Atomic.** :class:`RunWriter` writes everything into a temporary sibling
(``.RUN.tmp-<pid>-<token>``) and renames it into place in one step: a reader sees the
old run or the new one, never a mix. Replacing a run (``overwrite=True``) swaps the
folders with one ``renameat2(RENAME_EXCHANGE)`` call where Linux offers it (else two
renames, with a moment when no run is there), then deletes the old one, so no stale
``plots/`` or ``evaluation/`` survive. A temporary left by a killed save is deleted by
the next save to the same path. A folder without ``run.json`` is refused by
:func:`read_run` (and by ``LearnedReward.load``) with an error that says what is
missing; folders of s3rr-gym 0.1 are read when their ``report.json`` (written last
then) is there.

**Checked on reading.** Each file is checked against its digest as it is read
(:meth:`RunFolder.verified`; :meth:`RunFolder.verify` checks them all), and the values
read are type-checked and bounded (``docs/security.md``); runs of format 1 carry no
digests and are read unchecked.

**No accidental overwrite.** :func:`check_target` refuses an existing path unless
``overwrite`` is set, and refuses to replace anything that is not a run folder even
then; writers call it before any work starts.

Example:
    A fit's result saved (``save_run(result, path)`` is ``result.save(path)``) and read back
    (a fit of seconds, :meth:`~s3rr_gym.learner.S3RRRewardLearner.tiny`):

    >>> from s3rr_gym.learner import S3RRRewardLearner
    >>> from s3rr_gym.phase1.rollouts import random_episodes
    >>> from gymnasium import make
    >>> result = S3RRRewardLearner.tiny().fit(random_episodes(lambda: make("Pendulum-v1"), 2, seed=0), "Pendulum-v1")
    >>> path = save_run(result, "runs/pendulum", report=False)
    >>> run = read_run(path)
    >>> run.env_id, run.env_kwargs, run.reward().env_id, len(run.dataset()) == len(result.dataset)
    ('Pendulum-v1', {}, 'Pendulum-v1', True)
"""

from __future__ import annotations

import ctypes
import datetime as _dt
import errno
import json
import os
import re
import secrets
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Set, Tuple, Union

from s3rr_gym._util import atomic_write, canonical_json, fsync_dir, fsync_path, jsonable, package_version
from s3rr_gym.errors import ArtifactError, OutputExistsError
from s3rr_gym.evaluation.report import REPORT_FILE, build_report, write_plots
from s3rr_gym.logs import get_logger
from s3rr_gym.phase1.dataset import DegradationDataset, load_dataset, save_dataset
from s3rr_gym.phase2.curve import SigmoidCurve
from s3rr_gym.reward.ensemble import MANIFEST_FILE, RUN_FILES, RUN_MARKER, LearnedReward
from s3rr_gym.trust import damaged, file_env_id, sha256_bytes, sha256_file

log = get_logger("run_folder")

PathLike = Union[str, os.PathLike]

FORMAT = "s3rr_gym.run"
FORMAT_VERSION = 2
#: Versions :func:`read_run` opens: 1 had no digests (read as before), 2 records the
#: SHA-256 of every file (``run.json`` ``sha256``) and of itself (``manifest_sha256``).
READ_VERSIONS = (1, 2)
#: Written after the run was committed (``s3rr-gym evaluate``): not covered by digests.
UNHASHED_DIRS = ("evaluation",)
REWARD_DIR = "reward"
DATASET_FILE = "dataset.npz"
CURVE_FILE = "curve.json"
DIAGNOSTICS_FILE = "diagnostics.json"
CONFIG_FILE = "config.json"
#: What every run folder holds (``report.json`` and ``plots/`` are optional).
CORE_FILES = (REWARD_DIR, DATASET_FILE, CURVE_FILE, DIAGNOSTICS_FILE, CONFIG_FILE)
#: Keys of ``config.json``, all present in every run (``None`` when unknown); a
#: subset of the ``--config`` file keys of the CLI.
CONFIG_KEYS = ("seed", "airl", "rollout", "curve", "regression", "degrader", "env_kwargs", "n_jobs",
               "executor", "torch_threads")
#: Keys the report gets from the caller; ``None`` from Python where unknown.
REPORT_EXTRA_KEYS = ("env_kwargs", "demos_source", "command", "tensorboard_log")
_DATASET_KEYS = ("eta", "reference_return", "true_return", "source")

_TEMP = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<pid>\d+)-[0-9a-f]+$")
_ACTIVE: Set[str] = set()  # staging folders of this process's open writers


# -- the target path -----------------------------------------------------------------------
def looks_like_run(path: PathLike) -> bool:
    """Whether ``path`` is a folder written as a run folder (complete or not)."""
    p = Path(path)
    return p.is_dir() and any((p / n).exists() for n in (RUN_MARKER, REWARD_DIR, REPORT_FILE, DATASET_FILE))


def check_target(path: PathLike, *, overwrite: bool, hint: str = "pass overwrite=True") -> Path:
    """Check that a run folder may be written at ``path``, before any work starts.

    Absent paths and empty folders are fine. An existing run folder needs
    ``overwrite``; anything else that exists (a file, a folder of other things) is never
    replaced.

    Raises:
        OutputExistsError: the path exists and may not be replaced (the message names
            the fix, e.g. ``hint``).
    """
    p = Path(path)
    if not os.path.lexists(p) or (p.is_dir() and not p.is_symlink() and not any(p.iterdir())):
        return p
    if not looks_like_run(p) or p.is_symlink():
        kind = "a file" if p.is_file() else "a folder that is not an s3rr-gym run folder"
        raise OutputExistsError(f"{p} exists and is {kind}; refusing to replace it (overwrite replaces "
                                f"only run folders): choose another path")
    if not overwrite:
        raise OutputExistsError(f"{p} already holds a run; {hint} to replace it, or choose another path")
    return p


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return False
    return True


def clean_stale(path: PathLike) -> List[Path]:
    """Delete the temporaries that killed saves to ``path`` left beside it (their
    process is gone); returns what was deleted."""
    p = Path(path)
    removed = []
    try:
        siblings = list(p.parent.iterdir())
    except OSError:
        return removed
    for s in siblings:
        m = _TEMP.match(s.name)
        if not m or m.group("name") != p.name or str(s) in _ACTIVE:
            continue
        pid = int(m.group("pid"))
        if pid != os.getpid() and _pid_alive(pid):
            continue  # another process is saving there right now
        shutil.rmtree(s, ignore_errors=True)
        log.info("removed %s, left by an interrupted save", s)
        removed.append(s)
    return removed


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the system or the filesystem cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(str(a)), at_fdcwd, os.fsencode(str(b)), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _digests(root: Path) -> Dict[str, str]:
    """SHA-256 of every file under ``root`` (``/``-separated relative paths), except
    ``run.json`` and the later ``evaluation/`` additions."""
    out: Dict[str, str] = {}
    for dirpath, dirs, files in os.walk(root):
        rel_dir = Path(dirpath).relative_to(root)
        if rel_dir == Path("."):
            dirs[:] = [d for d in dirs if d not in UNHASHED_DIRS]
        for name in files:
            rel = (rel_dir / name).as_posix()
            if rel != RUN_MARKER:
                out[rel] = sha256_file(Path(dirpath, name))
    return dict(sorted(out.items()))


def _fsync_tree(root: Path) -> None:
    for dirpath, _, files in os.walk(root):
        for name in files:
            fsync_path(Path(dirpath, name))
        fsync_dir(Path(dirpath))


# -- writing ---------------------------------------------------------------------------------
def run_config(diagnostics: Mapping[str, Any], *, degrader: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """The content of ``config.json`` from a fit's diagnostics.

    ``degrader`` (``{"name": ..., <constructor arguments>}``, what the CLI was given)
    replaces the section built from the degrader's own ``config()``.
    """
    diag = dict(diagnostics or {})
    cfg = dict(diag.get("config") or {})
    execution = dict(diag.get("execution") or {})
    deg = dict(degrader) if degrader is not None else {"name": diag.get("degrader"),
                                                       **dict(diag.get("degrader_config") or {})}
    out = {
        "seed": diag.get("seed"),
        **{k: cfg.get(k) for k in ("airl", "rollout", "curve", "regression")},
        "degrader": deg,
        "env_kwargs": dict(diag.get("env_kwargs") or {}),
        "n_jobs": execution.get("n_jobs"),
        "executor": execution.get("executor"),
        "torch_threads": execution.get("torch_threads"),
    }
    return jsonable(out)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(data), indent=2))


class RunWriter:
    """Writes a run folder into a temporary sibling and renames it into place.

    Checks the target (:func:`check_target`) and cleans stale temporaries when made,
    so call it before the work; use it as a context manager: the folder is committed
    when the block ends normally and discarded when it raises.

    Args:
        path: the run folder.
        overwrite: replace an existing run folder (the whole folder).
        hint: how the error tells the user to overwrite (``"pass --overwrite"`` in
            the CLI).

    Attributes:
        staging: the temporary folder; write extra files there (e.g. ``tb/``).

    Example: ``with RunWriter(path) as w:`` then the fit and ``w.write_result(result)``
    in the block (the target was checked before the fit). A block that raises leaves
    nothing behind:

        >>> try:
        ...     with RunWriter("tries/x") as w:
        ...         raise RuntimeError("the fit failed")
        ... except RuntimeError:
        ...     pass
        >>> Path("tries/x").exists(), sorted(p.name for p in Path("tries").iterdir())
        (False, [])
    """

    def __init__(self, path: PathLike, *, overwrite: bool = False, hint: str = "pass overwrite=True"):
        self.path = check_target(path, overwrite=overwrite, hint=hint)
        self.overwrite, self.hint = bool(overwrite), hint
        clean_stale(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        token = secrets.token_hex(4)
        self.staging = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}-{token}")
        self.staging.mkdir()
        _ACTIVE.add(str(self.staging))
        self._env: Tuple[Optional[str], Dict[str, Any]] = (None, {})
        self._done = False

    # -- content ----------------------------------------------------------------------------
    def write_result(self, result: Any, *, report: bool = True, plots: bool = True,
                     demos: Optional[Sequence[Any]] = None, extra: Optional[Mapping[str, Any]] = None,
                     degrader: Optional[Mapping[str, Any]] = None) -> None:
        """Write an :class:`~s3rr_gym.S3RRResult`: reward, dataset, curve, diagnostics,
        config and, with ``report``, ``report.json`` (and ``plots/`` with ``plots``).

        Args:
            result: the fit's result.
            report, plots: write the report / the plots.
            demos: the demos the fit saw (for the report's demo statistics).
            extra: more report entries (the CLI's command line, demo source, ...).
            degrader: the ``config.json`` degrader section (see :func:`run_config`).
        """
        folder = self.staging
        diag = dict(result.diagnostics or {})
        env_kwargs = dict(diag.get("env_kwargs") or {})
        self._env = (diag.get("env_id", getattr(result.reward_net, "env_id", None)), env_kwargs)
        result.reward_net.save(folder / REWARD_DIR)
        (folder / CURVE_FILE).write_text(json.dumps(result.curve.to_dict(), indent=2))
        _write_json(folder / DIAGNOSTICS_FILE, diag)
        save_dataset(folder / DATASET_FILE, result.dataset)
        _write_json(folder / CONFIG_FILE, run_config(diag, degrader=degrader))
        if report:
            extras: Dict[str, Any] = {k: None for k in REPORT_EXTRA_KEYS}
            extras["env_kwargs"] = env_kwargs
            extras.update(dict(extra or {}))
            content = build_report(result, demos=demos, extra=extras)
            content.setdefault("demos", None)
            files = {name: name for name in (REWARD_DIR, DATASET_FILE, CURVE_FILE, DIAGNOSTICS_FILE)}
            files.update(write_plots(result, folder, demos=demos) if plots else {})
            content["files"] = files
            _write_json(folder / REPORT_FILE, content)

    def write_json(self, name: str, data: Any) -> Path:
        """Write one more JSON file into the run (e.g. the quickstart's report)."""
        path = self.staging / name
        _write_json(path, data)
        return path

    # -- commit / abort ---------------------------------------------------------------------
    def commit(self) -> Path:
        """Write ``run.json`` and rename the folder into place; returns its path.

        Raises:
            ArtifactError: the core files were not written, or the target appeared
                meanwhile and may not be replaced.
        """
        if self._done:
            raise ArtifactError(f"the run folder {self.path} was already committed or discarded")
        missing = [n for n in CORE_FILES if not (self.staging / n).exists()]
        if missing:
            raise ArtifactError(f"the run folder {self.path} lacks {', '.join(missing)}; write_result() first")
        env_id, env_kwargs = self._env
        files = sorted(p.name for p in self.staging.iterdir())
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "package_version": package_version(),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "env_id": env_id, "env_kwargs": jsonable(env_kwargs), "files": files,
            "sha256": _digests(self.staging),
        }
        manifest["manifest_sha256"] = sha256_bytes(canonical_json(manifest).encode())
        atomic_write(self.staging / RUN_MARKER, json.dumps(manifest, indent=2).encode())
        _fsync_tree(self.staging)
        try:
            check_target(self.path, overwrite=self.overwrite, hint=self.hint)  # it may have appeared meanwhile
        except BaseException:
            self.abort()  # no hidden staging copy is left behind
            raise
        if not os.path.lexists(self.path):
            try:
                os.rename(self.staging, self.path)
            except OSError as exc:  # another save took the path a moment ago
                self.abort()
                raise OutputExistsError(f"{self.path} appeared while this run was being saved; the new run "
                                        "was discarded (no staging copy left): save again") from exc
        elif _exchange(self.staging, self.path):
            shutil.rmtree(self.staging, ignore_errors=True)  # now the old run
        else:  # no atomic exchange here: two renames, the old run parked beside
            old = self.path.with_name(f".{self.path.name}.old-{os.getpid()}-{secrets.token_hex(4)}")
            os.rename(self.path, old)
            os.rename(self.staging, self.path)
            shutil.rmtree(old, ignore_errors=True)
        fsync_dir(self.path.parent)
        _ACTIVE.discard(str(self.staging))
        self._done = True
        return self.path

    def abort(self) -> None:
        """Discard the temporary folder (the target is left as it was)."""
        if not self._done:
            shutil.rmtree(self.staging, ignore_errors=True)
            _ACTIVE.discard(str(self.staging))
            self._done = True

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def save_run(result: Any, path: PathLike, *, report: bool = True, plots: bool = True,
             overwrite: bool = False, demos: Optional[Sequence[Any]] = None,
             extra: Optional[Mapping[str, Any]] = None) -> Path:
    """Write ``result`` as a run folder at ``path`` (see the module docstring).

    Raises:
        ArtifactError: ``path`` exists and ``overwrite`` is False, or it is not a run
            folder.
    """
    with RunWriter(path, overwrite=overwrite) as writer:
        writer.write_result(result, report=report, plots=plots, demos=demos, extra=extra)
    return writer.path


# -- reading ---------------------------------------------------------------------------------
def read_dataset(path: PathLike) -> DegradationDataset:
    """Read a ``dataset.npz`` (:func:`~s3rr_gym.phase1.dataset.load_dataset`), or the one
    of a run folder, checked against its ``run.json`` digest."""
    p = Path(path)
    return read_run(p).dataset() if p.is_dir() else load_dataset(p)


def _parse_json(raw: bytes, path: Path) -> Dict[str, Any]:
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise damaged(path, exc, "JSON file") from exc
    if not isinstance(data, dict):
        raise ArtifactError(f"{path} must hold a JSON object, got {type(data).__name__}")
    return data


def _read_json(path: Path) -> Dict[str, Any]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ArtifactError(f"cannot read {path}: {type(exc).__name__}: {exc}") from exc
    return _parse_json(raw, path)


@dataclass(frozen=True)
class RunFolder:
    """A complete run folder, as :func:`read_run` found it (files are read on demand).

    Attributes:
        path: the folder.
        manifest: ``run.json`` (empty for a folder of s3rr-gym 0.1).
        env_id: the env the reward was fitted on.
        env_kwargs: its ``gymnasium.make`` keywords.
        config: ``config.json`` (empty when absent in an old folder).
        report: ``report.json`` (empty when saved with ``report=False``).
    """

    path: Path
    manifest: Mapping[str, Any] = field(default_factory=dict)
    env_id: Optional[str] = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)
    report: Mapping[str, Any] = field(default_factory=dict)

    def verified(self, name: str) -> bytes:
        """The bytes of the run's file ``name`` (``/``-separated), checked against the
        SHA-256 ``run.json`` records for it (runs of format 1 have none).

        Raises:
            ArtifactError: the file is missing, not listed, or was edited or damaged
                after the save (the message names it).
        """
        p = self.path / name
        try:
            raw = p.read_bytes()
        except OSError as exc:
            raise ArtifactError(f"cannot read {p}: {type(exc).__name__}: {exc}") from exc
        digests = self.manifest.get("sha256") if self.manifest else None
        if isinstance(digests, dict):
            if name not in digests:
                raise ArtifactError(f"{p} is not covered by the digests in {self.path / RUN_MARKER}; refusing it")
            if sha256_bytes(raw) != digests[name]:
                raise ArtifactError(f"{p} does not match its SHA-256 in {self.path / RUN_MARKER}: it was edited or "
                                    "damaged after the save; refusing to load it")
        return raw

    def verify(self) -> None:
        """Check every file ``run.json`` covers (plots and TensorBoard logs too).

        Raises:
            ArtifactError: a missing, extra-in-manifest or modified file, named.
        """
        for name in dict(self.manifest.get("sha256") or {}):
            self.verified(name)

    def reward(self) -> LearnedReward:
        """The learned reward (``reward/``), its files checked against ``run.json``."""
        for name in (f"{REWARD_DIR}/{MANIFEST_FILE}", f"{REWARD_DIR}/reward.safetensors"):
            self.verified(name)
        return LearnedReward.load(self.path / REWARD_DIR)

    def dataset(self) -> DegradationDataset:
        """The degradation dataset (``dataset.npz``), terminal flags included."""
        self.verified(DATASET_FILE)
        return load_dataset(self.path / DATASET_FILE)

    def curve(self) -> SigmoidCurve:
        """The fitted curve (``curve.json``)."""
        path = self.path / CURVE_FILE
        data = _parse_json(self.verified(CURVE_FILE), path)
        try:
            return SigmoidCurve.from_dict(data)
        except (ValueError, KeyError, TypeError, OverflowError) as exc:
            raise ArtifactError(f"cannot read {path}: {type(exc).__name__}: {exc}") from exc

    def diagnostics(self) -> Dict[str, Any]:
        """``diagnostics.json``."""
        return _parse_json(self.verified(DIAGNOSTICS_FILE), self.path / DIAGNOSTICS_FILE)


def _incomplete(p: Path, missing: Sequence[str]) -> ArtifactError:
    present = sorted(x.name + ("/" if x.is_dir() else "") for x in p.iterdir())
    return ArtifactError(
        f"{p} is not a complete run folder: {', '.join(missing)} missing (present: "
        f"{', '.join(present) or 'nothing'}). Its save was interrupted or it was assembled by "
        f"hand: fit again (with overwrite), or load the reward alone with LearnedReward.load('{p / REWARD_DIR}')"
    )


def read_run(path: PathLike) -> RunFolder:
    """Open a run folder written by :class:`RunWriter` (or by s3rr-gym 0.1).

    Raises:
        ArtifactError: no folder there, or an incomplete one (the message names what
            is missing), or one of another format version.
    """
    p = Path(path)
    if not p.exists():
        raise ArtifactError(f"no run folder at {p}")
    if not p.is_dir():
        raise ArtifactError(f"{p} is a file, not a run folder")
    marker = p / RUN_MARKER
    if marker.is_file():
        manifest = _read_json(marker)
        if manifest.get("format") != FORMAT:
            raise ArtifactError(f"{marker} is not an s3rr-gym run manifest")
        version = manifest.get("format_version")
        if isinstance(version, bool) or version not in READ_VERSIONS:
            raise ArtifactError(f"{marker} has format_version {str(version)[:40]!r}; this "
                                f"s3rr_gym reads versions {', '.join(map(str, READ_VERSIONS))}")
        _check_manifest(manifest, marker)
        listed = [str(n) for n in manifest.get("files") or []]
        missing = [n for n in sorted(set(listed) | set(CORE_FILES)) if not (p / n).exists()]
        if missing:
            raise _incomplete(p, missing)
        run = RunFolder(path=p, manifest=manifest, env_id=file_env_id(manifest.get("env_id"), str(marker), plain=False),
                        env_kwargs=dict(manifest.get("env_kwargs") or {}))
        config = _parse_json(run.verified(CONFIG_FILE), p / CONFIG_FILE)
        report = _parse_json(run.verified(REPORT_FILE), p / REPORT_FILE) if (p / REPORT_FILE).is_file() else {}
        return RunFolder(path=p, manifest=manifest, env_id=run.env_id, env_kwargs=run.env_kwargs,
                         config=config, report=report)
    # s3rr-gym 0.1 wrote no run.json; its report.json came last
    if (p / REPORT_FILE).is_file() and (p / REWARD_DIR / MANIFEST_FILE).is_file():
        report = _read_json(p / REPORT_FILE)
        config = _read_json(p / CONFIG_FILE) if (p / CONFIG_FILE).is_file() else {}
        env_kwargs = dict(report.get("env_kwargs") or config.get("env_kwargs") or {})
        return RunFolder(path=p, env_id=report.get("env_id"), env_kwargs=env_kwargs, config=config, report=report)
    raise _incomplete(p, [RUN_MARKER] + [n for n in CORE_FILES if not (p / n).exists()])


def _check_manifest(manifest: Dict[str, Any], marker: Path) -> None:
    """Types of ``run.json``'s fields and, from format 2 on, its own digest."""
    files = manifest.get("files")
    if files is not None and not (isinstance(files, list) and all(isinstance(n, str) for n in files)):
        raise ArtifactError(f"{marker}: files must be a list of names")
    if any(n in ("", ".", "..") or "/" in n or "\\" in n for n in files or []):
        raise ArtifactError(f"{marker}: files must be plain names inside the run folder")
    kwargs = manifest.get("env_kwargs")
    if kwargs is not None and not (isinstance(kwargs, dict)):
        raise ArtifactError(f"{marker}: env_kwargs must be a JSON object, got {type(kwargs).__name__}")
    if manifest.get("format_version") == 1:
        log.warning("%s is a run of format 1 (no digests): its files are read without an integrity check", marker)
        return
    digests = manifest.get("sha256")
    if not (isinstance(digests, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in digests.items())):
        raise ArtifactError(f"{marker}: sha256 must map file names to digests")
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    if manifest.get("manifest_sha256") != sha256_bytes(canonical_json(body).encode()):
        raise ArtifactError(f"{marker} does not match its own SHA-256: it was edited or damaged after the "
                            "save; refusing to open the run")


def open_reward(path: PathLike) -> Tuple[LearnedReward, Optional[RunFolder]]:
    """(reward, run) for a run folder, or (reward, ``None``) for a bare reward folder
    (the ``reward/`` of a run, one written by ``LearnedReward.save``, or a folder that
    holds only such a ``reward/``).

    Raises:
        ArtifactError: neither a reward folder nor a complete run folder.
    """
    p = Path(path)
    if (p / MANIFEST_FILE).is_file():
        return LearnedReward.load(p), None
    if (p / REWARD_DIR / MANIFEST_FILE).is_file() and not any((p / n).exists() for n in RUN_FILES):
        return LearnedReward.load(p / REWARD_DIR), None  # a reward in a folder, not a run
    run = read_run(p)
    return run.reward(), run
