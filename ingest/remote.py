"""A fleet folder on an fsspec URL (``s3://bucket/prefix``), mirrored into a local folder the readers take."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .discover import FLIGHT_SUFFIXES, MOCAP_SUFFIXES
from .lake import write_atomic, write_json_atomic
from .ulog import IngestError

__all__ = ["Mirror", "check_folder", "mirror_folder", "mirror_of"]

_MANIFEST = ".ddtune-mirror.json"
_SPEC_NAMES = ("ddtune.toml",)
_SPEC_SUFFIX = ".ddtune.toml"


@dataclass(frozen=True)
class Mirror:
    """A remote folder's local copy: ``root`` holds the files at their paths relative to ``url``."""

    url: str
    root: Path
    fetched: tuple[str, ...]  # relative paths downloaded by this call (the rest were up to date)

    def url_of(self, path: str | os.PathLike) -> str:
        """The URL a mirrored file came from; a path outside the mirror is returned as given.

        Examples
        --------
        >>> m = Mirror("s3://fleet/logs", Path("/home/m/s3/fleet/logs"), ())
        >>> m.url_of("/home/m/s3/fleet/logs/a/x.ulg"), m.url_of("/elsewhere/y.ulg")
        ('s3://fleet/logs/a/x.ulg', '/elsewhere/y.ulg')
        """
        try:
            relative = Path(path).relative_to(self.root)
        except ValueError:
            return str(path)
        return f"{self.url.rstrip('/')}/{relative.as_posix()}"


def mirror_of(url: str, into: Path) -> Path:
    """The local folder under ``into`` that mirrors ``url``: ``<into>/<scheme>/<bucket>/<prefix>``.

    Examples
    --------
    >>> mirror_of("s3://fleet/logs/", Path("/home/mirror")).as_posix()
    '/home/mirror/s3/fleet/logs'
    """
    scheme, _, rest = url.partition("://")
    parts = [p for p in PurePosixPath(rest).parts if p not in ("", "/", ".", "..")]
    return into.joinpath(scheme.lower(), *parts)


def mirror_folder(url: str, pattern: str, into: Path) -> Mirror:
    """Bring the logs under ``url`` matching ``pattern`` (and the spec files and mocap files beside them) to ``into``.

    A file already mirrored with the same size and the store's version tag (S3's ETag, else its
    modification time) is not downloaded again, so a nightly retune fetches only what arrived.
    Each download lands under a temporary name and is renamed into place: a killed mirror leaves
    no partial log. Credentials and endpoints are the protocol's own (for S3: ``AWS_*``
    variables, ``AWS_ENDPOINT_URL`` for a server other than AWS).
    """
    fs, base = _filesystem(url)
    base = base.rstrip("/")
    try:
        listing = fs.find(base, detail=True)
        matched = {_relative(p, base) for p in fs.glob(f"{base}/{pattern}")}
    except FileNotFoundError:
        raise IngestError(f"{url}: no such folder") from None
    except Exception as exc:  # the protocol's own errors too (botocore's NoCredentialsError is no OSError)
        raise IngestError(f"{url}: cannot list it ({type(exc).__name__}: {exc})") from None
    files = {_relative(p, base): info for p, info in listing.items() if info.get("type", "file") == "file"}
    stems = {
        str(PurePosixPath(r).with_suffix("")) for r in matched if PurePosixPath(r).suffix.lower() in FLIGHT_SUFFIXES
    }
    wanted = sorted(
        r
        for r in files
        if (r in matched and PurePosixPath(r).suffix.lower() in FLIGHT_SUFFIXES)
        or PurePosixPath(r).name in _SPEC_NAMES
        or r.endswith(_SPEC_SUFFIX)
        or (PurePosixPath(r).suffix.lower() in MOCAP_SUFFIXES and str(PurePosixPath(r).with_suffix("")) in stems)
    )
    root = mirror_of(url, into)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / _MANIFEST
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    fetched = []
    for relative in wanted:
        info = files[relative]
        tag = {"size": int(info.get("size") or 0), "version": str(info.get("ETag") or info.get("mtime") or "")}
        local = root / relative
        if manifest.get(relative) == tag and local.is_file() and local.stat().st_size == tag["size"]:
            continue
        try:
            write_atomic(local, lambda tmp, remote=f"{base}/{relative}": fs.get_file(remote, tmp))
        except Exception as exc:  # as above: a backend's errors are its own classes
            raise IngestError(f"{url}/{relative}: cannot download it ({type(exc).__name__}: {exc})") from None
        manifest[relative] = tag
        fetched.append(relative)
    if fetched:
        write_json_atomic(manifest_path, manifest)
    return Mirror(url, root, tuple(fetched))


def check_folder(url: str) -> None:
    """Raise :class:`IngestError` in one line unless ``url`` is a folder this machine can list."""
    fs, base = _filesystem(url)
    try:
        found = fs.isdir(base.rstrip("/"))
    except Exception as exc:  # the protocol's own errors too (botocore's NoCredentialsError is no OSError)
        raise IngestError(f"{url}: cannot list it ({type(exc).__name__}: {exc})") from None
    if not found:
        raise IngestError(f"{url}: no such folder")


def _filesystem(url: str):
    """(the fsspec filesystem of ``url``, its path within it); a missing protocol package is one line."""
    import fsspec

    try:
        return fsspec.core.url_to_fs(url)
    except ImportError as exc:
        raise IngestError(f"{url}: {exc} (for S3: pip install 'ddtune[s3]')") from None
    except ValueError as exc:
        raise IngestError(f"{url}: not a URL fsspec reads ({exc})") from None


def _relative(path: str, base: str) -> str:
    return PurePosixPath(path).relative_to(PurePosixPath(base)).as_posix()
