"""The named exceptions of fdid: every failure a user can cause or meet has a class here, and the
command line turns any of them into a one-line message and a non-zero exit."""

from __future__ import annotations


class FdidError(Exception):
    """Base of every error fdid raises on purpose."""


class ConfigError(FdidError):
    """A configuration file, key, value or command-line argument is wrong."""


class BundleError(FdidError):
    """The model bundle is missing, corrupt (sha256 mismatch) or inconsistent (shapes, fields)."""


class DataError(FdidError):
    """A recording or campaign cannot be read or holds no usable IMU data."""


class LinkError(FdidError):
    """The MAVLink connection cannot be opened or was lost."""


class MissingDependencyError(FdidError):
    """An optional dependency (the training extra) is not installed."""


def require_extra(module: str, pin: str) -> None:
    """Fail with an install hint, not an ImportError, when ``module`` of the training extra is
    absent."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError:
        raise MissingDependencyError(
            f"this command needs the training extra: pip install 'fdid[train]' ({pin})"
        ) from None


def require_torch() -> None:
    """:func:`require_extra` for torch (``fdid train``, ``fdid export``)."""
    require_extra("torch", "torch==2.13.0")
