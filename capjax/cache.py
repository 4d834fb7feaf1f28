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

The persistent cache keeps XLA's output, but a warm start still traces the Python program
(diffrax's solve: most of a warm start's wait) to find the cache key. `StoredFunction` skips
that: the first process exports the traced program (`jax.export`, StableHLO) to
`FOLDER/exports/`, keyed by everything that determines it (`export_key`: the function, the
argument tree with its static values and leaf shapes and dtypes, the versions of capjax (and
a digest of its source), jax, jaxlib, equinox and diffrax, the platform); a later process
deserializes it instead of tracing, and the executable then comes from the compilation cache.
A stored export that is truncated, corrupt or for another key is ignored and rewritten. The
files are pickles checked by a SHA-256 digest: keep the folder as private as any code cache.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import pickle
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ENV = "CAPJAX_CACHE_DIR"
OFF = ("", "off", "none", "0", "false")
EXPORTS = "exports"  # the stored exports' subfolder of the cache folder
# jax.monitoring events of `StoredFunction` (`run.CompileCounter` listens to them)
EXPORT_LOADED = "/capjax/export/loaded"
EXPORT_STORED = "/capjax/export/stored"
EXPORT_LOAD_SPAN = "/capjax/export/load_duration"
_MAGIC = b"CAPJAXEX1\n"
_log = logging.getLogger(__name__)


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


def enable_compilation_cache(path: str | os.PathLike | None = None, min_compile_time_s: float = 0.0) -> Path | None:
    """Store and reuse compiled programs in `cache_dir(path)` (None: the cache stays off).

    Call it before the first compile of the process (the CLI does at start). Programs that
    compiled in under `min_compile_time_s` seconds are not stored. By default every program
    is: building a model runs ~36 small eager operations that compile in 20-60 ms each and
    load in a few (about 1.3 s of a warm start on a loaded 2-core box, for 140 KB of entries).
    Returns the folder in use."""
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
    """(number of entries, bytes) in the cache folder, its stored exports included."""
    folder = cache_dir(path)
    if folder is None or not folder.is_dir():
        return 0, 0
    files = [f for f in folder.rglob("*") if f.is_file()]
    return len(files), sum(f.stat().st_size for f in files)


def clear_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Delete the cache folder with its contents, compiled programs and stored exports alike
    (`capjax cache clear`); returns the folder."""
    folder = cache_dir(path)
    if folder is not None and folder.is_dir():
        shutil.rmtree(folder)
    return folder


def export_count(path: str | os.PathLike | None = None) -> int:
    """Number of stored exports (`StoredFunction`) in the cache folder."""
    folder = cache_dir(path)
    if folder is None or not (folder / EXPORTS).is_dir():
        return 0
    return sum(1 for _ in (folder / EXPORTS).glob("*.jaxexport"))


def exports_folder() -> Path | None:
    """Where `StoredFunction` keeps its exports: `exports/` in the compilation cache folder
    in use (`jax_compilation_cache_dir`), None while the cache is off."""
    import jax

    folder = getattr(jax.config, "jax_compilation_cache_dir")  # noqa: B009 (no typed accessor)
    return None if not folder else Path(folder) / EXPORTS


# the packages whose source is in every key: capjax's programs; a package that stores its own
# programs (`inverse`) adds itself (`StoredFunction(sources=...)`), and its classes are then trusted
SOURCES = ("capjax",)


@functools.cache
def _source_digest(package: str) -> str:
    """A digest of the source files of the installed `package` (its paths and contents)."""
    import importlib.util

    spec = importlib.util.find_spec(package)
    roots = [] if spec is None or spec.submodule_search_locations is None else spec.submodule_search_locations
    source = hashlib.sha256()
    for root in map(Path, roots):
        for f in sorted(root.rglob("*.py")):
            source.update(f.relative_to(root).as_posix().encode())
            source.update(f.read_bytes())
    return source.hexdigest()


@functools.cache
def _environment(sources: tuple[str, ...] = SOURCES) -> str:
    """What, besides the function and its arguments, determines a traced program: the versions
    of capjax (and a digest of the source files of the packages `sources`, capjax's by default, so
    that an edited checkout never reuses an older program), jax, jaxlib, equinox and diffrax, the
    backend and device, float64."""
    from importlib.metadata import version

    import jax

    from . import __version__

    device = jax.devices()[0]
    return (
        f"capjax {__version__} "
        + " ".join(f"{p} {_source_digest(p)}" for p in sources)
        + "; "
        + "; ".join(f"{p} {version(p)}" for p in ("jax", "jaxlib", "equinox", "diffrax"))
        + f"; {device.platform} {device.device_kind}; x64 {jax.config.read('jax_enable_x64')}"
    )


# what makes a key unstable or ambiguous: a memory address, a local function, an elided array repr
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+|<locals>|\.\.\.")


# the packages whose classes may appear in a stored program's arguments: capjax (its source is in
# the key) and installed libraries (their versions are); a class from anywhere else (a user's own
# law or far field, whose code may change between processes) keeps the program from being stored
TRUSTED = ("builtins", "numpy", "jax", "jaxlib", "equinox", "diffrax", "optimistix", "lineax", "capjax")


def _node_types(treedef, found: set) -> set:
    data = treedef.node_data()
    if data is not None:
        found.add(data[0])
    for child in treedef.children():
        _node_types(child, found)
    return found


def export_key(
    name: str, treedef, leaves, dynamic, trusted: tuple[str, ...] = TRUSTED, sources: tuple[str, ...] = SOURCES
) -> str | None:
    """The text that identifies the program `name` traces for arguments of tree `treedef` whose
    `leaves` are arrays where `dynamic` (described by shape, dtype and weak type) and static
    values elsewhere (described by `repr`), with the full names of the tree's classes. None when
    a class comes from outside the packages `trusted` (its code is in no key), when it names something by its
    memory address (a static function or object without a stable `repr`) or elides part of a
    value (a large static array's `repr`): such a program is never stored."""
    types = _node_types(treedef, set()) | {type(leaf) for leaf, dyn in zip(leaves, dynamic) if not dyn}
    if not all(t.__module__.split(".")[0] in trusted + sources for t in types):
        return None
    parts = [
        name,
        _environment(sources),
        str(treedef),
        " ".join(sorted(f"{t.__module__}.{t.__qualname__}" for t in types)),
    ]
    for leaf, dyn in zip(leaves, dynamic):
        if dyn:
            weak = bool(getattr(leaf, "weak_type", False))
            parts.append(f"{tuple(leaf.shape)} {leaf.dtype}{' weak' if weak else ''}")
        else:
            parts.append(f"{type(leaf).__qualname__} {leaf!r}")
    text = "\n".join(parts)
    return None if _ADDRESS.search(text) else text


class _Entry:
    """A program of `StoredFunction`: the jitted call of its export (or, where it cannot be
    exported, the traced function) and the tree of its outputs."""

    def __init__(self, call: Callable, out_tree=None):
        self.call = call
        self.out_tree = out_tree


class StoredFunction:
    """`fn(*args)` compiled once per argument structure and kept across processes.

    Arrays (`equinox.is_array`) among the leaves of `args` are traced inputs, every other leaf
    is static (as `equinox.filter_jit` does). The first call for an argument structure traces
    `fn` once into a `jax.export.Exported`, stores it (`exports_folder()`, when the compilation
    cache is on) and calls it; a later process with the same `export_key` deserializes it and
    traces nothing. Every call runs the same exported program, stored or not, so outputs are
    bitwise equal whichever way it was obtained (and equal to `equinox.filter_jit(fn)`'s:
    tests/test_cache.py). Arguments under a JAX transformation (tracers), arguments without a
    stable key, and programs `jax.export` refuses go through `equinox.filter_jit(fn)` instead.

    A stored export that cannot be read (truncated, corrupt, another key) is ignored and
    replaced; failing to write one only costs the next process a trace. `folder` overrides
    where the exports are kept; `trusted` names the packages whose classes may appear in the
    arguments of a stored program (`export_key`), and `sources` those whose source files are in
    its key (capjax; a package storing its own programs names itself too, and is trusted)."""

    def __init__(
        self,
        fn: Callable,
        name: str | None = None,
        folder: str | os.PathLike | None = None,
        trusted: tuple[str, ...] = TRUSTED,
        sources: tuple[str, ...] = SOURCES,
    ):
        import equinox as eqx

        self.fn = fn
        self.name = name or f"{fn.__module__}.{fn.__qualname__}"
        self.folder = None if folder is None else Path(folder)  # None: `exports_folder()` at each first call
        self.trusted = trusted
        self.sources = tuple(sources)
        self._jit = eqx.filter_jit(fn)
        self._memo: dict[str, _Entry] = {}
        functools.update_wrapper(self, fn, updated=())  # not its __dict__: a jit wrapper's fields would replace ours

    def __call__(self, *args):
        import equinox as eqx
        import jax
        import jax.core

        leaves, treedef = jax.tree.flatten(args)
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return self._jit(*args)
        dynamic = [eqx.is_array(leaf) for leaf in leaves]
        key = export_key(self.name, treedef, leaves, dynamic, self.trusted, self.sources)
        if key is None:
            return self._jit(*args)
        entry = self._memo.get(key)
        if entry is None:
            entry = self._memo[key] = self._entry(key, treedef, leaves, dynamic)
        if entry.out_tree is None:
            return self._jit(*args)
        out = entry.call(*[leaf for leaf, dyn in zip(leaves, dynamic) if dyn])
        return jax.tree.unflatten(entry.out_tree, out)

    def file(self, key: str) -> Path | None:
        """The stored export's file for `key` (None while the compilation cache is off)."""
        folder = exports_folder() if self.folder is None else self.folder
        if folder is None:
            return None
        digest = hashlib.sha256(key.encode()).hexdigest()[:32]
        short = re.sub(r"\W+", "_", self.name.split("[", 1)[0].rsplit(".", 1)[-1])  # no '-': `_prune` splits on it
        return folder / f"{short}-{_environment_digest(self.sources)}-{digest}.jaxexport"

    def _entry(self, key: str, treedef, leaves, dynamic) -> _Entry:
        import jax

        specs = [
            jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, weak_type=bool(getattr(leaf, "weak_type", False)))
            for leaf, dyn in zip(leaves, dynamic)
            if dyn
        ]
        path = self.file(key)
        loaded = None if path is None else _load(path, key, specs)
        if loaded is not None:
            exported, out_tree = loaded
            return _Entry(jax.jit(exported.call), out_tree)
        static = [leaf for leaf, dyn in zip(leaves, dynamic) if not dyn]
        trees = []

        def flat(*arrays):
            arrays_it, static_it = iter(arrays), iter(static)
            full = [next(arrays_it) if dyn else next(static_it) for dyn in dynamic]
            out_leaves, out_tree = jax.tree.flatten(self.fn(*jax.tree.unflatten(treedef, full)))
            trees.append(out_tree)
            return out_leaves

        try:
            exported = _export(jax.jit(flat), specs)
        except Exception as e:  # e.g. a non-array output or an effect jax.export refuses
            _log.info("%s: not exported (%s: %s); traced in every process", self.name, type(e).__name__, e)
            return _Entry(self._jit)
        if path is not None:
            _store(path, key, exported, trees[-1])
            _prune(path)
        return _Entry(jax.jit(exported.call), trees[-1])


def _export(jitted, specs):
    """`jax.export.export(jitted)(*specs)`; where the program calls library routines whose custom-call
    targets carry no cross-version guarantee (LAPACK's QR or SVD of a least-squares solve), they are
    allowed: a stored export is keyed by the jaxlib version (`_environment`), so it only ever runs
    with the jaxlib that exported it."""
    import jax

    try:
        return jax.export.export(jitted)(*specs)
    except ValueError as e:
        if "custom calls" not in str(e):
            raise
    targets = sorted(set(re.findall(r"custom_call @([\w.$-]+)", jitted.lower(*specs).as_text())))
    checks = [jax.export.DisabledSafetyCheck.custom_call(t) for t in targets]
    return jax.export.export(jitted, disabled_checks=checks)(*specs)


@functools.cache
def _environment_digest(sources: tuple[str, ...] = SOURCES) -> str:
    return hashlib.sha256(_environment(sources).encode()).hexdigest()[:8]


def _prune(path: Path) -> None:
    """Delete the exports of the same function stored by another capjax source or library
    version (they can never be loaded again): a checkout under development keeps one set."""
    short, env, _ = path.name.rsplit("-", 2)
    for old in path.parent.glob(f"{short}-*.jaxexport"):
        parts = old.name.rsplit("-", 2)
        if len(parts) != 3 or parts[1] != env:
            old.unlink(missing_ok=True)


def _store(path: Path, key: str, exported, out_tree) -> None:
    """Write `exported` and its output tree to `path` atomically (temporary file + rename)."""
    import jax
    import numpy as np

    try:
        skeleton = jax.tree.unflatten(out_tree, [np.zeros((), np.int8)] * out_tree.num_leaves)
        payload = pickle.dumps({"key": key, "out": skeleton, "exported": bytes(exported.serialize())})
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(_MAGIC + hashlib.sha256(payload).digest() + payload)
        os.replace(tmp, path)
    except Exception as e:  # a full disk, a read-only folder, no flatbuffers: the next process traces
        _log.info("%s: not stored (%s: %s)", path, type(e).__name__, e)
        return
    jax.monitoring.record_event(EXPORT_STORED)


def _load(path: Path, key: str, specs) -> tuple[Any, Any] | None:
    """The export stored at `path` for `key` and its output tree, or None (absent, unreadable,
    corrupt, another key or other input shapes)."""
    import jax

    t0 = time.time()
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        n = len(_MAGIC)
        if data[:n] != _MAGIC or hashlib.sha256(data[n + 32 :]).digest() != data[n : n + 32]:
            raise ValueError("bad header or digest")
        stored = pickle.loads(data[n + 32 :])
        if stored["key"] != key:
            raise ValueError("stored for another key")
        exported = jax.export.deserialize(bytearray(stored["exported"]))
        out_tree = jax.tree.structure(stored["out"])
        # shapes and dtypes (an export does not keep weak types; the key does)
        shapes = [(tuple(a.shape), a.dtype) for a in exported.in_avals]
        if shapes != [(tuple(s.shape), s.dtype) for s in specs]:
            raise ValueError("other input shapes")
        if out_tree.num_leaves != len(exported.out_avals):
            raise ValueError("output tree does not match")
    except Exception as e:  # ignored, never fatal: traced again and overwritten
        _log.warning("capjax: ignoring the stored export %s (%s: %s)", path, type(e).__name__, e)
        return None
    jax.monitoring.record_event(EXPORT_LOADED)
    jax.monitoring.record_event_time_span(EXPORT_LOAD_SPAN, t0, time.time())
    return exported, out_tree


__all__ = [
    "ENV",
    "SOURCES",
    "EXPORTS",
    "TRUSTED",
    "StoredFunction",
    "cache_dir",
    "cache_size",
    "clear_compilation_cache",
    "default_cache_dir",
    "enable_compilation_cache",
    "export_count",
    "export_key",
    "exports_folder",
]
