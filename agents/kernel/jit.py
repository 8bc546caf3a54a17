"""The one place numba is imported: ``jit`` compiles a plain-loop function, cached on disk.

Rules:
1. Every kernel (``agents.kernel``, ``world.kernel``) is ``jit(fn)`` or
   ``jit(fn, parallel=True)``: nopython, ``cache=True``, numpy's error model (a float
   division by zero gives inf or nan, as numpy does, instead of raising) and never
   ``fastmath``: no reassociation and no fused multiply-add, so every floating operation
   rounds exactly as the numpy law's does.
2. The cache, keyed by source. numba keys a cached function by its own file only, so a change
   in a helper it inlines from another file would leave the old code cached and running. So
   each kernel's cache folder is named by a hash of every ``.py`` file of its own package and
   of this one (``agents/kernel``): any edit there compiles afresh. The folder is beside the
   source (``__pycache__/tfa-kernels-<hash>``, so a fresh clone compiles once, on its first
   run), else under ``$NUMBA_CACHE_DIR`` when that is set, else under the user's cache
   (``$XDG_CACHE_HOME`` or ``~/.cache``, ``tfa-swarm``) where the source folder is read-only
   (a system install). Where nothing can be written, the kernel still runs, compiled once
   per process, and ``CACHE_OK`` is False. On this 2-core machine, loaded: compiling takes
   about 20–40 s, loading from the cache well under 1 s.
3. ``parallel=True`` kernels split work over robots only (``prange``, from here): every
   robot's result, and the kept state of that robot alone (its neighbour list), is computed
   by one thread from inputs no thread writes, so the thread count never changes a result.
4. ``entry`` gives a kernel's compiled entry point for one set of argument types, to call
   it without numba's dispatcher, which types every argument again on every call. For the
   agent's reply reader (``agents.kernel.reply``), whose ``Law`` is a 17-field tuple, a call
   took 2.8 µs through the dispatcher and 1.4 through the entry point, and with cold caches
   (a call 50 ms after the last) 130 against 78 µs of CPU. The entry point takes exactly
   those types (another raises ``TypeError``); where numba keeps no such entry point, the
   dispatcher itself is given.
"""

from __future__ import annotations

import functools
import hashlib
import os
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])

#: False when numba could not find a writable cache folder for some kernel (rule 2).
CACHE_OK = True
#: numba's settings (untyped in its stubs); ``CACHE_DIR`` is set around each decoration (rule 2).
_CONFIG: Any = numba.config
_TYPEOF: Callable[[Any], Any] = numba.typeof  # untyped in numba's stubs
#: numba's parallel range, for the ``parallel=True`` kernels' outer loops (rule 3).
prange = numba.prange


@functools.cache
def _stamp(folders: tuple[str, ...]) -> str:
    """A hash of the names and bytes of every ``.py`` file in ``folders`` (rule 2)."""
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted(Path(folder).glob("*.py")):
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(fn: Callable[..., Any]) -> str:
    """The cache folder of kernel ``fn`` (rule 2)."""
    home = Path(fn.__code__.co_filename).resolve().parent
    name = "tfa-kernels-" + _stamp(tuple(sorted({str(home), str(Path(__file__).resolve().parent)})))
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.path.join(os.environ["NUMBA_CACHE_DIR"], name)
    if os.access(home, os.W_OK):
        return str(home / "__pycache__" / name)
    user = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(user, "tfa-swarm", name)


def jit(fn: F, *, parallel: bool = False, inline: bool = False) -> F:
    """``fn`` compiled by numba (rule 1), with an on-disk cache where one can be written.

    Args:
        fn: A plain-loop function of scalars and arrays.
        parallel: Compile ``prange`` loops to threads (rule 3).
        inline: Inline ``fn`` into its compiled callers (numba's ``inline="always"``): small
            helpers called per candidate cost a call and reference counting otherwise.
    """
    global CACHE_OK
    options: dict[str, Any] = {"error_model": "numpy", "parallel": parallel,
                               "inline": "always" if inline else "never"}
    shared = _CONFIG.CACHE_DIR
    _CONFIG.CACHE_DIR = cache_dir(fn)  # read once, by the cache made here (rule 2)
    try:
        compiled = numba.njit(cache=True, **options)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        CACHE_OK = False
        compiled = numba.njit(cache=False, **options)(fn)
    finally:
        _CONFIG.CACHE_DIR = shared
    return cast(F, compiled)


def entry(kernel: F, *args: Any) -> F:
    """``kernel``'s compiled entry point for the types of ``args`` (rule 4), compiled or
    loaded from the cache by calling it once on ``args``; the dispatcher ``kernel`` itself
    when numba keeps none."""
    kernel(*args)
    try:
        key = tuple(_TYPEOF(a) for a in args)
        return cast(F, cast(Any, kernel).overloads[key].entry_point)
    except (AttributeError, KeyError, ValueError):  # another numba, or untyped arguments
        return kernel


def renamed(fn: F, name: str) -> F:
    """A copy of ``fn`` named ``name``: numba keys its cache by a function's module, name and
    signature (not by options such as ``parallel``), so a function compiled two ways needs two
    names."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    copy.__doc__ = fn.__doc__
    copy.__annotations__ = dict(fn.__annotations__)
    return cast(F, copy)


def threads() -> int:
    """Threads the parallel kernels use (numba's, ``NUMBA_NUM_THREADS``)."""
    return int(numba.get_num_threads())
