"""Where a fleet's files live: a local folder, or an fsspec URL (``s3://bucket/prefix``) as a UPath."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

if TYPE_CHECKING:
    from upath import UPath

__all__ = ["Folder", "LocationError", "check_reachable", "folder", "is_local", "is_url"]

Folder: TypeAlias = "Path | UPath"
"""A folder ddtune reads and writes: a local ``Path``, or a ``UPath`` on an fsspec filesystem (same methods)."""


class LocationError(ValueError):
    """A URL this machine cannot use: its protocol's package is missing, or the place cannot be reached."""


def is_url(source: str | os.PathLike) -> bool:
    """True for ``scheme://...`` (any fsspec protocol but a local file), False for a local path.

    Examples
    --------
    >>> is_url("s3://fleet/logs"), is_url("/data/fleet"), is_url("file:///data/fleet"), is_url("C:/x")
    (True, False, False, False)
    """
    match = re.match(r"^([A-Za-z][A-Za-z0-9+.-]+)://", str(source))
    return bool(match) and match.group(1).lower() != "file"


def is_local(where: Folder) -> bool:
    """True for a local ``Path``; False for a folder on another fsspec filesystem."""
    return isinstance(where, Path)


def folder(where: str | os.PathLike | Folder) -> Folder:
    """``where`` as a folder: a local path absolute, a URL as a ``UPath`` (its filesystem from fsspec).

    A ``UPath`` is returned as it is. Credentials and endpoints are the protocol's own (for S3 the
    ``AWS_*`` variables, ``AWS_ENDPOINT_URL`` for a server other than AWS).

    Examples
    --------
    >>> folder("/data/lake").as_posix(), folder("file:///data/lake").as_posix()
    ('/data/lake', '/data/lake')
    >>> str(folder("memory://fleet/lake") / "logs")
    'memory://fleet/lake/logs'
    """
    if isinstance(where, Path):
        return where.absolute()
    if not isinstance(where, str | os.PathLike):  # a UPath already
        return where
    text = os.fspath(where)
    if not is_url(text):
        return Path(text.removeprefix("file://")).absolute()
    try:
        from upath import UPath

        return UPath(text)
    except ImportError as exc:
        raise LocationError(f"{text}: {exc} (for S3: pip install 'ddtune[s3]')") from None
    except ValueError as exc:
        raise LocationError(f"{text}: not a URL fsspec reads ({exc})") from None


def check_reachable(where: Folder) -> None:
    """Raise :class:`LocationError` in one line unless the bucket (the first part) of a URL folder can be reached.

    A local folder always passes: it is made on the first write. A folder in object storage is a
    prefix that writes make, but its bucket has to exist and the credentials have to reach it.

    Examples
    --------
    >>> check_reachable(folder("/nowhere/yet"))
    >>> check_reachable(folder("memory://no-such-root/lake"))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ingest.location.LocationError: memory://no-such-root/lake: no such bucket 'no-such-root', or not one ...
    """
    if is_local(where):
        return
    bucket = where.path.strip("/").split("/")[0]
    try:
        found = where.fs.exists(bucket) or where.fs.exists(f"/{bucket}")
    except ImportError as exc:  # UPath makes its filesystem on first use
        raise LocationError(f"{where}: {exc} (for S3: pip install 'ddtune[s3]')") from None
    except Exception as exc:  # the protocol's own errors (botocore's NoCredentialsError is no OSError)
        raise LocationError(f"{where}: cannot reach it ({type(exc).__name__}: {exc})") from None
    if not found:
        # s3fs answers False, not an error, for a bucket its credentials cannot list, or without any
        raise LocationError(f"{where}: no such bucket {bucket!r}, or not one the credentials in use can see")
