"""JAX's persistent compilation cache: a program compiled once is loaded from disk by later
processes instead of being compiled again (XLA compilation is most of a short run's wait).

The folder is, in order: the `path` given to `enable_compilation_cache` (the CLI's
`--cache-dir`), the environment variable `CAPJAX_CACHE_DIR`, the user's cache folder
(`platformdirs.user_cache_path("capjax") / "jax"`, e.g. `~/.cache/capjax/jax`). The values
`off`, `none`, `0` or an empty string switch the cache off. JAX keys every entry by the
program, the compile options, the jaxlib version and the device, so an entry never serves a
different program; an unreadable entry is skipped with a warning and compiled afresh.

Only programs without host callbacks can be stored. capjax's solves carry none: their failure
diagnoses come back as data (`integrate.Status`, `throw=False`), and the first step reaches
diffrax through the step-size controller (`integrate.solve.FirstStepPID`) so that diffrax's
traced-time input check (an `equinox.error_if` callback) is not compiled in; `capjax run` draws
its progress bar between segments. `simulate(..., progress=True)` (diffrax's progress meter) and
save times traced inside diffrax (`simulate` with `saveat`) do carry callbacks: those solves are
compiled in every process.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

ENV = "CAPJAX_CACHE_DIR"
OFF = ("", "off", "none", "0", "false")


def default_cache_dir() -> Path:
    """The user's cache folder for capjax's compiled programs (platformdirs)."""
    import platformdirs

    return platformdirs.user_cache_path("capjax") / "jax"


def cache_dir(path: str | os.PathLike | None = None) -> Path | None:
    """The cache folder chosen by `path`, else `CAPJAX_CACHE_DIR`, else the default; None if off."""
    value = os.environ.get(ENV) if path is None else os.fspath(path)
    if value is None:
        return default_cache_dir()
    if value.strip().lower() in OFF:
        return None
    return Path(value).expanduser()


def enable_compilation_cache(path: str | os.PathLike | None = None, min_compile_time_s: float = 0.5) -> Path | None:
    """Store and reuse compiled programs in `cache_dir(path)` (None: the cache stays off).

    Call it before the first compile of the process (the CLI does at start). Programs that
    compiled in under `min_compile_time_s` seconds are not stored (loading costs about as
    much). Returns the folder in use."""
    import jax

    folder = cache_dir(path)
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"compilation cache: cannot create the folder {folder} ({e.strerror}); set {ENV}=off") from e
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


def cache_size(path: str | os.PathLike | None = None) -> tuple[int, int]:
    """(number of entries, bytes) in the cache folder."""
    folder = cache_dir(path)
    if folder is None or not folder.is_dir():
        return 0, 0
    files = [f for f in folder.rglob("*") if f.is_file()]
    return len(files), sum(f.stat().st_size for f in files)


def clear_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Delete the cache folder's contents (`capjax cache clear`); returns the folder."""
    folder = cache_dir(path)
    if folder is not None and folder.is_dir():
        shutil.rmtree(folder)
    return folder


__all__ = ["ENV", "cache_dir", "cache_size", "clear_compilation_cache", "default_cache_dir", "enable_compilation_cache"]
