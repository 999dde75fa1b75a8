"""A report folder's guard and its swap: a report replaces another only whole.

The report (:mod:`studies.report`) is built in a hidden staging folder beside ``OUT``
(:func:`staged_output`) and swapped in only when the whole study has succeeded, so a
reader never sees a half-written report and a failed run leaves the previous one intact.
:func:`check_output` refuses a folder that holds another study's report (or anything that
is not a report) instead of mixing files into it. A rerun of the same study replaces
exactly the files the old ``study.json`` lists (no stale figure survives) and keeps
anything else in ``OUT``: a file the user added survives. What a killed run leaves beside
``OUT`` (its staging folder, a half-done swap, an old report half deleted) is cleaned up,
or the swap finished, by the next run into ``OUT`` (:func:`clean_debris`); only folders
this module made are touched (real folders of this user holding its marker, never a
symlink), and each is deleted with its marker last (:func:`_remove`), so a run killed
while deleting leaves a folder the next run still knows. ``OUT`` given as a symlink to a
folder is written through (the report goes into its target). Folders get the umask's mode.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

from models.arguments import check_folder
from models.errors import InputError

if TYPE_CHECKING:
    from .schema import Spec

MANIFEST = "study.json"
#: the marker file in every staging and swap folder this module makes (see :func:`clean_debris`)
MARKER = ".smo-tune-debris"
log = logging.getLogger("studies")


def read_manifest(out: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``study.json`` of a report folder, ``None`` if there is none."""
    p = Path(out) / MANIFEST
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"output folder {str(out)!r}: unreadable {MANIFEST}: {exc}") from None
    if not isinstance(data, dict) or "study" not in data:
        raise InputError(f"output folder {str(out)!r}: {MANIFEST} names no study")
    return data


def output_folder(out: str | os.PathLike[str]) -> Path:
    """``out`` as an absolute, normalised path (``.`` becomes the working directory's
    name); a symlink to a folder is followed, so the report goes into its target.

    Raises
    ------
    InputError
        ``out`` is the root folder, or a symlink that does not lead to a folder.
    """
    p = Path(os.path.abspath(out))
    if p.is_symlink():
        if not p.is_dir():
            raise InputError(
                f"--out {str(out)!r} is a symlink to {os.readlink(p)!r}, which is not a "
                "folder; give a folder or a symlink to one"
            )
        p = Path(os.path.realpath(p))
    if p.parent == p:
        raise InputError(f"--out {str(out)!r} is the root folder; give a folder below it")
    return p


def check_output(out: str | os.PathLike[str], spec: Spec) -> str:
    """Refuse an output folder that is not free for ``spec``'s report.

    Returns ``"new"`` (missing or empty folder) or ``"refresh"`` (holds a report of the
    same study, which will be replaced as a whole).

    Raises
    ------
    InputError
        ``out`` is a file, holds another study's report, or holds files but no report.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        check_folder(out, "a folder for the report")
    if not out.exists() or not any(out.iterdir()):
        return "new"
    manifest = read_manifest(out)
    if manifest is None:
        raise InputError(
            f"output folder {str(out)!r} is not empty and holds no smo-tune report "
            f"(no {MANIFEST}); give a new or empty folder"
        )
    if manifest["study"] != spec.name:
        raise InputError(
            f"output folder {str(out)!r} holds the report of study {manifest['study']!r}, "
            f"not {spec.name!r}; give another --out or delete that folder"
        )
    return "refresh"


@contextlib.contextmanager
def staged_output(out: str | os.PathLike[str], spec: Spec) -> Iterator[Path]:
    """Yield a staging folder; on success it replaces the report in ``out``.

    First the debris of killed runs into ``out`` is cleaned (:func:`clean_debris`), then
    the guard (:func:`check_output`) runs, before any work. On an exception the staging
    folder is removed and ``out`` is untouched. On success the files the old
    ``study.json`` lists are replaced by the new report; anything else in ``out`` (a
    file the user added) is kept, and a user file at a path the new report writes is
    refused (:func:`_swap`). The staging folder is ``.<out>.staging-XXXXXXXX`` beside
    ``out`` (:func:`output_folder`), made with the umask's mode, and held by an ``flock``
    while the run lives, so a later run never removes the folder of a live one.
    """
    out = output_folder(out)
    clean_debris(out)
    check_output(out, spec)
    made = [q for q in (out.parent, *out.parent.parents) if not q.exists()]  # innermost first
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = _make_dir(out.parent, f".{out.name}.staging-")
    try:
        with _claimed(stage):
            yield stage
            check_output(out, spec)  # nobody put another study there meanwhile
            _swap(stage, out, read_manifest(out))
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        for q in made:  # a failed run leaves no folder it made
            with contextlib.suppress(OSError):
                q.rmdir()
        raise


#: the names of staging and swap folders beside ``OUT``: ``.OUT.staging-XXXXXXXX``,
#: ``.OUT.old-XXXXXXXX`` (8 characters, as ``tempfile.mkdtemp`` and :func:`_make_dir` make)
_DEBRIS = r"(staging|old)-[a-z0-9_]{8}"


def clean_debris(out: str | os.PathLike[str]) -> list[Path]:
    """Remove what killed runs into ``out`` left beside it; returns what was removed.

    A run killed while it builds (``kill -9``, a power cut) leaves its staging folder
    ``.OUT.staging-*``, which is removed. A run killed while it swaps the new report in
    leaves ``.OUT.old-*/report``, the previous report with the user's files: if ``OUT``
    is missing it is put back as ``OUT``; otherwise the user's files still in it (those
    its ``study.json`` does not list) are moved back into ``OUT``. Folders held by a live
    run (its ``flock``) are left alone, and so is anything this module did not make
    (:func:`_ours`: a symlink, another user's folder, a folder without :data:`MARKER`),
    with one warning.
    """
    out = Path(out)
    if not out.parent.is_dir():
        return []
    pattern = re.compile(re.escape(f".{out.name}.") + _DEBRIS)
    found = []
    for p in out.parent.iterdir():
        m = pattern.fullmatch(p.name)
        if not m:
            continue
        if not _ours(p, m.group(1) == "old"):
            log.warning("left %s alone: it looks like debris but smo-tune did not make it", p)
            continue
        found.append((m.group(1) != "old", p.name, p))
    removed = []
    for _, _, p in sorted(found):  # swaps first: one may need its staged report gone
        fd = _try_claim(p)
        if fd is None:  # a live run
            continue
        try:
            if p.name.startswith(f".{out.name}.old-"):
                if not _recover(p, out):
                    continue
            else:
                _remove(p)
            removed.append(p)
            log.info("removed %s, left by a killed run", p)
        finally:
            os.close(fd)
    return removed


def _ours(p: Path, swap: bool) -> bool:
    """Whether ``p`` is a staging or (``swap``) swap folder this module made: a real
    folder of this user with :data:`MARKER` in it, and in a swap folder ``report`` (if
    there) a real folder of this user too."""

    def mine(q: Path, kind: int) -> bool:
        try:
            st = q.lstat()
        except OSError:
            return False
        return stat.S_IFMT(st.st_mode) == kind and st.st_uid == os.getuid()

    if not (mine(p, stat.S_IFDIR) and mine(p / MARKER, stat.S_IFREG)):
        return False
    return not swap or not os.path.lexists(p / "report") or mine(p / "report", stat.S_IFDIR)


def user_entries(folder: Path, manifest: dict[str, Any] | None) -> list[str]:
    """What in a report ``folder`` is not the report: the paths (relative, ``/``) of the
    files, links and folders its ``manifest`` does not list, outermost only."""
    files = manifest.get("files") if manifest else None
    listed = {MANIFEST, MARKER}  # the marker: left in OUT by a run killed mid-swap
    if isinstance(files, list):
        listed |= {PurePosixPath(f).as_posix() for f in files if isinstance(f, str)}
    report_dirs = {p.as_posix() for f in listed for p in PurePosixPath(f).parents}
    found: list[str] = []
    for root, dirs, names in os.walk(folder):
        here = PurePosixPath(Path(root).relative_to(folder).as_posix())
        for d in list(dirs):
            rel = (here / d).as_posix()
            if rel not in report_dirs or (Path(root) / d).is_symlink():
                found.append(rel)
                dirs.remove(d)
        found += [(here / n).as_posix() for n in names if (here / n).as_posix() not in listed]
    return sorted(found)


def _swap(stage: Path, out: Path, manifest: dict[str, Any] | None) -> None:
    """Put the report built in ``stage`` in place of the one in ``out``, keeping the
    user's files (:func:`user_entries` of the old ``manifest``).

    ``out`` moves aside to ``.OUT.old-*/report``, ``stage`` becomes ``out``, the user's
    files move over, and the old report is deleted. A crash in between leaves the old
    folder for :func:`clean_debris` to finish the swap on the next run.

    Raises
    ------
    InputError
        A user file sits at a path the new report writes (nothing is changed).
    """
    if not out.exists():
        os.replace(stage, out)
        (out / MARKER).unlink()
        return
    if not any(out.iterdir()):  # an empty folder (maybe the working directory): fill it
        (stage / MARKER).unlink()
        for p in sorted(stage.iterdir(), key=lambda q: q.name == MANIFEST):  # manifest last
            os.replace(p, out / p.name)
        stage.rmdir()
        return
    mine = user_entries(out, manifest)
    clash = [rel for rel in mine if _occupied(stage, rel)]
    if clash:
        raise InputError(
            f"output folder {str(out)!r}: {clash[0]!r} is not part of the previous report "
            f"(not listed in its {MANIFEST}) and the new report writes that path; move it "
            "away and rerun (the previous report is unchanged)"
        )
    old = _make_dir(out.parent, f".{out.name}.old-")
    with _claimed(old):
        os.replace(out, old / "report")
        try:
            os.replace(stage, out)
        except BaseException:
            os.replace(old / "report", out)
            raise
        (out / MARKER).unlink()
        left = _restore(old / "report", out, mine)
        if left:  # pragma: no cover - only a racing writer gets here (clash checked)
            log.warning("kept %s: %s could not be moved back into %s", old, left, out)
            return
        _remove(old)


def _recover(old: Path, out: Path) -> bool:
    """Finish a swap a killed run left in ``old`` (see :func:`clean_debris`); True when
    ``old`` is gone."""
    prev = old / "report"
    if prev.is_dir() and not prev.is_symlink():  # (checked by _ours; never follow a link)
        if not out.exists():  # killed before the new report moved in: put the old back
            os.replace(prev, out)
        else:
            try:
                manifest = read_manifest(prev)
            except InputError:
                manifest = None
            # no study.json: the killed run was deleting the old report, which it does
            # only once every file of the user's is back in OUT; the rest is the report
            mine = user_entries(prev, manifest) if manifest is not None else []
            left = _restore(prev, out, mine)
            if left:
                log.warning("kept %s: %s would overwrite files in %s", old, left, out)
                return False
    _remove(old)
    return True


def _remove(folder: Path) -> None:
    """Delete a staging or swap ``folder``, its :data:`MARKER` last: a run killed
    meanwhile leaves a folder :func:`clean_debris` still knows as its own."""
    for p in folder.iterdir():
        if p.name != MARKER:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    (folder / MARKER).unlink(missing_ok=True)
    folder.rmdir()


def _restore(src: Path, dst: Path, rels: Sequence[str]) -> list[str]:
    """Move the entries ``rels`` from ``src`` to the same paths in ``dst``; returns
    those that could not move (their path is taken in ``dst``)."""
    left = []
    for rel in rels:
        s, d = src / rel, dst / rel
        if not os.path.lexists(s):
            continue
        if _occupied(dst, rel):
            left.append(rel)
            continue
        d.parent.mkdir(parents=True, exist_ok=True)
        os.replace(s, d)
    return left


def _occupied(folder: Path, rel: str) -> bool:
    """Whether ``folder / rel`` is taken (it, or a file where one of its folders goes)."""
    up = [folder / q for q in PurePosixPath(rel).parents if q != PurePosixPath(".")]
    return os.path.lexists(folder / rel) or any(q.is_file() or q.is_symlink() for q in up)


def _make_dir(parent: Path, prefix: str) -> Path:
    """A new folder ``prefix`` + 8 hex digits in ``parent``, with the umask's mode (not
    ``tempfile.mkdtemp``'s 0700: the staging folder becomes the report), holding the
    empty file :data:`MARKER` (what :func:`clean_debris` recognises)."""
    while True:
        p = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            os.mkdir(p)
            break
        except FileExistsError:  # pragma: no cover - 1 in 4e9
            continue
    os.close(os.open(p / MARKER, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
    return p


@contextlib.contextmanager
def _claimed(folder: Path) -> Iterator[None]:
    """Hold an ``flock`` on ``folder`` (the kernel drops it when the process dies)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _try_claim(folder: Path) -> int | None:
    """An open, ``flock``-ed descriptor of ``folder``, or None if a live run holds it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd
