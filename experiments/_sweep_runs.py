"""The run-folder operations a sweep needs: one run into a folder, a folder installed
atomically, and a lock on the sweep's folder."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from formation.errors import ConfigError


def run_to_folder(
    target: str,
    out: Path,
    *,
    seed: int,
    overrides: Iterable[str],
    figures: bool = False,
    quiet: bool = True,
) -> dict[str, Any]:
    from experiments.commands import run_job

    res = run_job(
        {
            "target": target,
            "overrides": list(overrides),
            "seed": seed,
            "out": str(out),
            "figures": figures,
            "gif": False,
        }
    )
    doc = res["doc"]
    doc.setdefault("verdict", _verdict(doc))
    import json

    from analysis.atomic import write_text

    write_text(Path(out) / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return doc


def _verdict(doc: Mapping[str, Any]) -> dict[str, Any]:
    m = doc["metrics"]
    reasons = [k for k in ("collisions", "boundary_violations") if (m.get(k) or 0) > 0]
    if reasons:
        return {"verdict": "failed", "reasons": reasons}
    return {"verdict": "completed", "reasons": []}


def install_folder(files: Mapping[str, bytes], target: Path) -> None:
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        old = None
        if target.exists():
            old = target.parent / f".{target.name}.old-{os.getpid()}"
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def folder_lock(folder: Path):
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".lock"
    fh = open(path, "a+")
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"{folder}: another sweep is writing here (lock {path})") from None
        yield
    finally:
        fh.close()
