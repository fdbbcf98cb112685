"""Output folders of batch jobs (`data convert`, `data synth`, `data cache`): a job writes only into a folder
that is new, empty, or already its own (it resumes there), never over another job's output."""

from __future__ import annotations

import json
from pathlib import Path

from gendrive.data.errors import ReadError
from gendrive.data.shards import MANIFEST


def claim_output_dir(out: str | Path, kind: str, markers: tuple[str, ...]) -> Path:
    """Check that `out` may receive the output of a job of `kind`, and create it.

    A folder is the job's own when its `manifest.json` names `kind`, or when it holds one of `markers` (the
    job's resume files, written before any manifest).

    Args:
        out: the output folder.
        kind: the `kind` the job writes into its manifest (e.g. "gendrive converted dataset").
        markers: names of files or folders only this kind of job writes.

    Returns:
        `out` as a Path (created).

    Raises:
        ReadError: `out` is a file, or a non-empty folder holding something else (named in the message).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReadError(out, "the output must be a folder, and this is a file")
    if out.is_dir() and any(out.iterdir()):
        manifest = out / MANIFEST
        if manifest.is_file():
            try:
                found = json.loads(manifest.read_text()).get("kind", "an unknown kind of output")
            except (json.JSONDecodeError, AttributeError, UnicodeDecodeError):
                found = "an unreadable manifest.json"
            if found != kind:
                raise ReadError(
                    out, f"holds {found}, not a {kind}: writing here would overwrite it; choose another --out"
                )
        elif not any((out / marker).exists() for marker in markers):
            names = sorted(p.name for p in out.iterdir())
            shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
            raise ReadError(out, f"is not empty ({shown}) and holds no {kind}; choose a new or empty --out")
    out.mkdir(parents=True, exist_ok=True)
    return out
