"""A campaign's directory: its manifest, one file per finished run, the event log.

Layout of ``OUT``::

    campaign.json     the manifest: settings (what every run depends on), runs asked
    runs/run-000012.json   one finished run (:func:`cevkf.campaign.shot_run.execute_run`)
    events.jsonl      one line per session start, submission, finished or failed run
    results.csv, summary.json, report.html   written when every run has finished

A run file is written as soon as its run has finished, to a temporary file beside
it and renamed into place (:func:`cevkf.tables.atomic_path`), so that at every
moment it is either absent or complete: a campaign killed at any point, even by
SIGKILL, keeps every run it finished, and a run that was not written is simply
run again when the campaign is restarted. A finished run's file is never written
again. The manifest is the directory's marker: a directory without it is never
used or replaced.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cevkf import __version__
from cevkf.campaign.plan import CampaignSettings
from cevkf.errors import InputError, OutputError
from cevkf.tables import atomic_path

MANIFEST = "campaign.json"
RUNS_DIR = "runs"
EVENTS = "events.jsonl"
KIND = "cevkf montecarlo campaign"
FORMAT = 1


def run_path(out: Path, index: int) -> Path:
    """Where run ``index``'s file goes."""
    return out / RUNS_DIR / f"run-{index:06d}.json"


def _write_json(path: Path, doc: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")


def _normal(doc: Any) -> Any:
    """``doc`` as it reads back from JSON (tuples become lists, ...)."""
    return json.loads(json.dumps(doc))


def _first_difference(a: Any, b: Any, where: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}{k}"
            d = _first_difference(a[k], b[k], f"{where}{k}.")
            if d is not None:
                return d
        return None
    return None if a == b else where.rstrip(".")


def _lookup(doc: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(doc, dict) or part not in doc:
            return "(absent)"
        doc = doc[part]
    return doc


@dataclass(frozen=True)
class Campaign:
    """An open campaign directory.

    Attributes
    ----------
    out : Path
        The directory.
    settings : CampaignSettings
        Its settings (those of the manifest).
    runs : int
        Runs asked for now (may be more than an earlier session asked: the
        campaign is extended).
    resumed : bool
        Whether the directory already held this campaign.
    """

    out: Path
    settings: CampaignSettings
    runs: int
    resumed: bool

    def finished(self) -> set[int]:
        """Indices of the runs whose file is present (complete, by construction)."""
        d = self.out / RUNS_DIR
        if not d.is_dir():
            return set()
        done = set()
        for p in d.glob("run-*.json"):
            try:
                done.add(int(p.stem.split("-", 1)[1]))
            except ValueError:
                continue
        return done

    def write_run(self, record: dict[str, Any]) -> Path:
        """Write a finished run's record atomically; refuses to overwrite a finished run."""
        index = int(record["spec"]["index"])
        path = run_path(self.out, index)
        if path.exists():
            raise OutputError("run already finished: its file is never rewritten", path=path)
        _write_json(path, record)
        return path

    def read_run(self, index: int) -> dict[str, Any]:
        """A finished run's record."""
        path = run_path(self.out, index)
        try:
            doc: dict[str, Any] = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"not a valid run file ({exc})", path=path) from None
        return doc

    def log(self, event: str, **fields: Any) -> None:
        """Append one event line (JSON) to ``events.jsonl``, flushed."""
        line = json.dumps({"t_unix_s": time.time(), "event": event, **fields}) + "\n"
        fd = os.open(self.out / EVENTS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode())
        finally:
            os.close(fd)


def _manifest(settings: CampaignSettings, runs: int) -> dict[str, Any]:
    return {
        "kind": KIND,
        "format": FORMAT,
        "cevkf_version": __version__,
        "runs": runs,
        "settings": _normal(settings.to_dict()),
    }


def remove_stale_temporaries(out: Path) -> int:
    """Remove half-written temporary files a killed session left (``.run-*.tmp``)."""
    n = 0
    for d in (out, out / RUNS_DIR):
        if d.is_dir():
            for p in d.glob(".*.tmp"):
                p.unlink(missing_ok=True)
                n += 1
    return n


def open_campaign(
    out: str | Path, settings: CampaignSettings, runs: int, *, force: bool = False
) -> Campaign:
    """Create the campaign directory, or reopen it to resume (see the module docstring).

    An existing directory is reopened only if its manifest has the same settings;
    ``runs`` may grow (the campaign is extended) but not shrink. With ``force`` an
    existing campaign (never another directory) is deleted and started afresh.

    Raises
    ------
    OutputError
        The directory exists and is not a campaign, or holds a campaign with other
        settings (without ``force``), naming the first setting that differs (exit 3).
    """
    import shutil

    o = Path(out)
    mpath = o / MANIFEST
    if o.exists() and not o.is_dir():
        raise OutputError("exists and is not a directory", path=o)
    if o.is_dir() and any(o.iterdir()) and not mpath.is_file():
        raise OutputError(
            f"directory exists and is not a campaign (it has no {MANIFEST}); choose another -o",
            path=o,
        )
    wanted = _manifest(settings, runs)
    if mpath.is_file():
        try:
            old = json.loads(mpath.read_text())
        except json.JSONDecodeError as exc:
            raise OutputError(f"not a valid manifest ({exc})", path=mpath) from None
        if not isinstance(old, dict) or old.get("kind") != KIND:
            raise OutputError("not a campaign manifest", path=mpath)
        diff = _first_difference(old.get("settings"), wanted["settings"])
        if diff is not None or int(old.get("runs", 0)) > runs:
            if not force:
                if diff is not None:
                    was, now = _lookup(old.get("settings"), diff), _lookup(wanted["settings"], diff)
                    raise OutputError(
                        f"holds a campaign with other settings: {diff} was {was!r}, this "
                        f"command asks for {now!r} (the same settings resume it; --force "
                        "starts over; or choose another -o)",
                        path=mpath,
                    )
                raise OutputError(
                    f"holds a campaign of {old.get('runs')} runs; --runs {runs} would drop "
                    "some (ask at least as many to resume or extend it; --force starts over)",
                    path=mpath,
                )
            shutil.rmtree(o)
        else:
            remove_stale_temporaries(o)
            if int(old.get("runs", 0)) != runs:
                _write_json(mpath, wanted)
            return Campaign(o, settings, runs, resumed=True)
    o.mkdir(parents=True, exist_ok=True)
    (o / RUNS_DIR).mkdir(exist_ok=True)
    _write_json(mpath, wanted)
    return Campaign(o, settings, runs, resumed=False)


def read_manifest(out: str | Path) -> tuple[CampaignSettings, int]:
    """Settings and run count of an existing campaign directory."""
    mpath = Path(out) / MANIFEST
    if not mpath.is_file():
        raise InputError(f"not a campaign directory (no {MANIFEST})", path=Path(out))
    doc = json.loads(mpath.read_text())
    return CampaignSettings.from_dict(doc["settings"]), int(doc["runs"])


__all__ = [
    "EVENTS",
    "MANIFEST",
    "RUNS_DIR",
    "Campaign",
    "open_campaign",
    "read_manifest",
    "remove_stale_temporaries",
    "run_path",
]
