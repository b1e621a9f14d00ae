"""CasADi Functions made quick: NLP solvers and hot Functions compiled to C (cached on disk),
and calls on numbers through buffers.

CasADi generates the C code of an NLP's functions (objective, constraints, their
derivatives); gcc turns it into a shared library that IPOPT (or the SQP method) then calls
instead of CasADi's virtual machine. Compiling costs about a second, so the library is kept
in a cache keyed by a hash of the generated code: the next run of the same model and
transcription loads it in milliseconds. Without a C compiler the interpreted solver is used.
A Function evaluated on grids again and again is compiled the same way once it is hot
(:func:`hot`). Numbers go in and out through a Function's buffer (:class:`Evaluator`,
:func:`numeric`, :func:`mapped`): microseconds where CasADi's conversions cost tens.

The cache lives in ``$LAUNCHOPT_CACHE`` (default ``~/.cache/launchopt``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import casadi as ca
import numpy as np

#: Flags of the C compiler (-O1 compiles in a third of the time of -O2 at the same speed here).
CFLAGS = ("-O1", "-shared", "-fPIC")

#: Larger generated code is interpreted: gcc's time grows faster than the code (measured here:
#: 0.5 MB in 1 s, 1.6 MB in 3-9 s, 3.1 MB in 12 s, 6.9 MB in 116 s), more than a study would win back.
MAX_SOURCE_BYTES = 3_500_000


def cache_dir() -> Path:
    """Where compiled NLP libraries are kept."""
    return Path(os.environ.get("LAUNCHOPT_CACHE") or Path.home() / ".cache" / "launchopt")


def compiler() -> str | None:
    """The C compiler used, or None when there is none."""
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


def _key(data: bytes) -> str:
    """The cache key of what is compiled from ``data`` (with these flags, by this CasADi)."""
    return hashlib.sha256(data + " ".join(CFLAGS).encode() + ca.__version__.encode()).hexdigest()[:24]


def _library(name: str, code: bytes, source: Path, key: str | None = None) -> Path | None:
    """The cached shared library of this C code (kept under ``key``, by default its code's
    hash), compiled now if it is not cached yet."""
    cc = compiler()
    if cc is None or len(code) > MAX_SOURCE_BYTES:
        return None
    library = cache_dir() / f"{name}_{key or _key(code)}.so"
    if not library.exists():
        library.parent.mkdir(parents=True, exist_ok=True)
        partial = library.with_suffix(f".{os.getpid()}.tmp")
        result = subprocess.run([cc, *CFLAGS, "-o", str(partial), str(source), "-lm"], capture_output=True, text=True)
        if result.returncode != 0:
            partial.unlink(missing_ok=True)
            return None
        os.replace(partial, library)  # atomic: a concurrent run sees all or nothing
    return library


#: CasADi writes generated code into the working directory, which is the whole process's:
#: threads (e.g. of a Dask worker) take turns.
_CWD_LOCK = threading.Lock()


def _compiled(name: str, generate, key: str | None = None) -> Path | None:
    """Generate C code with ``generate(file name)`` (CasADi writes into the working
    directory, so in a scratch one) and return its cached library (see :func:`_library`)."""
    with tempfile.TemporaryDirectory() as tmp, _CWD_LOCK:
        here = os.getcwd()
        try:
            os.chdir(tmp)
            source = Path(tmp) / generate(f"{name}.c")
        finally:
            os.chdir(here)
        return _library(name, source.read_bytes(), source, key)


def compiled_function(function: ca.Function, jit: bool = True, jacobian: bool = False,
                      key: str | None = None) -> ca.Function:
    """``function`` compiled to C (cached on disk, under ``key`` when given), or itself when
    that is not possible; with its Jacobian in the same library when ``jacobian`` (what
    CVODES asks a DAE for)."""
    if not jit or compiler() is None:
        return function

    def with_jacobian(file: str) -> str:
        generator = ca.CodeGenerator(file)
        generator.add(function)
        generator.add(function.jacobian())
        generator.generate()
        return file

    library = _compiled(function.name(), with_jacobian if jacobian else function.generate, key)
    return ca.external(function.name(), str(library)) if library else function


#: A Function evaluated on grids this many times in a process is compiled (see :func:`hot`).
HOT_CALLS = 16

_HOT: dict[int, list] = {}


def hot(function: ca.Function, jacobian: bool = False) -> ca.Function:
    """``function`` until it has been asked for HOT_CALLS times, then its compiled version
    (:func:`compiled_function`, cached on disk; with its Jacobian when ``jacobian``): a
    phase's event evaluated on every sample of every scanned launch (the HCW's normal force,
    thousands of samples a scan) runs in C, and so does the right-hand side CVODES calls,
    while a few simulations never wait for a compiler. A version compiled by an earlier
    process (cached under the hash of the Function's serialization) is used at once."""
    entry = _HOT.get(id(function))
    if entry is None:
        key = _key(function.serialize().encode() + (b" jacobian" if jacobian else b"")) if compiler() else None
        entry = _HOT[id(function)] = [function, 0, None, key]  # the Function is kept: its id stays its own
        library = cache_dir() / f"{function.name()}_{key}.so" if key is not None else None
        if library is not None and library.exists():
            entry[2] = ca.external(function.name(), str(library))
    entry[1] += 1
    if entry[2] is None and entry[1] >= HOT_CALLS and entry[3] is not None:
        entry[2] = compiled_function(function, jacobian=jacobian, key=entry[3])
    return entry[2] if entry[2] is not None else function


def nlp_solver(name: str, nlp: dict, options: dict, jit: bool = True,
               library: Path | None = None, plugin: str = "ipopt") -> tuple[ca.Function, Path | None]:
    """An ``nlpsol`` (IPOPT, or another CasADi ``plugin`` such as ``sqpmethod``); compiled
    (and cached) when ``jit`` and a compiler are available.

    ``library``: the compiled functions of this same NLP for this same plugin (e.g. for other
    options), used as they are.

    Returns
    -------
    (solver, the library of its compiled functions or None)
    """
    if library is not None:
        return ca.nlpsol(name, plugin, str(library), options), library
    solver = ca.nlpsol(name, plugin, nlp, options)
    library = _compiled(name, solver.generate_dependencies) if jit and compiler() else None
    if library is None:
        return solver, None
    return ca.nlpsol(name, plugin, str(library), options), library


class Evaluator:
    """A numeric Function called on numpy arrays through a :meth:`casadi.Function.buffer`:
    the inputs are copied into bound arrays and the outputs read from bound arrays, without
    CasADi's conversions to and from DM (5x faster on a map of a thousand columns). Called
    like the Function, it returns numpy arrays (a tuple of them for several outputs). An
    argument CasADi would broadcast (a column for a map's every column, a scalar) is
    broadcast the same way; anything else (symbols, other shapes) goes to the Function."""

    #: Above this many numbers in and out a buffer is not kept between calls.
    KEEP = 4_000_000

    def __init__(self, function: ca.Function):
        self.function = function
        self.shapes_in = [(function.size1_in(i), function.size2_in(i)) for i in range(function.n_in())]
        self.shapes_out = [(function.size1_out(i), function.size2_out(i)) for i in range(function.n_out())]
        dense_in = all(function.sparsity_in(i).is_dense() for i in range(function.n_in()))
        dense_out = all(function.sparsity_out(i).is_dense() for i in range(function.n_out()))
        size = sum(r * c for r, c in self.shapes_in + self.shapes_out)
        # FunctionBuffer: CasADi >= 3.6; __call__ (for maps) wants dense outputs, values() scatters sparse ones
        self.buffered = dense_in and size > 0 and hasattr(function, "buffer")
        self.dense_out = dense_out
        self.nnz_out = [function.nnz_out(i) for i in range(function.n_out())]
        sparsities = [function.sparsity_out(i) for i in range(function.n_out())]
        self.found_out = [None if sp.is_dense() else np.array(sp.find(), dtype=int)  # column-major places
                          for sp in sparsities]
        self.keep = size <= self.KEEP
        self.names_in = function.name_in()
        self.names_out = function.name_out()
        self._local = threading.local()

    def _buffers(self):
        held = getattr(self._local, "held", None)
        if held is None:
            buffer, run = self.function.buffer()
            ins = [np.zeros(r * c) for r, c in self.shapes_in]
            outs = [np.zeros(n) for n in self.nnz_out]
            for i, a in enumerate(ins):
                buffer.set_arg(i, memoryview(a))
            for i, a in enumerate(outs):
                buffer.set_res(i, memoryview(a))
            held = (buffer, run, ins, outs)
            if self.keep:
                self._local.held = held
        return held

    def __call__(self, *args):
        if not (self.buffered and self.dense_out) or len(args) != len(self.shapes_in):
            return self.function(*args)
        values = []
        for x, (r, c) in zip(args, self.shapes_in):
            if not isinstance(x, (np.ndarray, float, int)):
                return self.function(*args)
            x = np.asarray(x, dtype=float)
            x = x.reshape(-1, 1) if x.ndim < 2 else x
            if x.shape == (r, c):
                values.append(x)
            elif x.size == 1 or (x.shape[0] == r and x.shape[1] and c % x.shape[1] == 0):
                values.append(np.broadcast_to(x, (r, c)) if x.size == 1 else np.tile(x, (1, c // x.shape[1])))
            elif x.size == r * c and (r == 1 or c == 1) and min(x.shape) == 1:
                values.append(x.reshape(r, c))
            else:
                return self.function(*args)
        try:
            buffer, run, ins, outs = self._buffers()
        except (NotImplementedError, RuntimeError, TypeError):  # a CasADi whose buffers take other arguments
            self.buffered = False
            return self.function(*args)
        for a, x in zip(ins, values):
            a[:] = x.ravel(order="F")
        run()
        if buffer.ret() != 0:  # let CasADi say what went wrong
            return self.function(*args)
        out = tuple(a.reshape((c, r)).T.copy() for a, (r, c) in zip(outs, self.shapes_out))
        return out[0] if len(out) == 1 else out

    def values(self, *args) -> tuple[np.ndarray, ...]:
        """The outputs at numeric arguments (each of the input's size, or a scalar), each
        flattened column-major, in a tuple: the quickest call (a few microseconds where
        CasADi's conversions cost tens)."""
        if self.buffered and len(args) == len(self.shapes_in):
            try:
                buffer, run, ins, outs = self._buffers()
            except (NotImplementedError, RuntimeError, TypeError):
                self.buffered = False
            else:
                for a, x in zip(ins, args):
                    x = np.asarray(x, dtype=float)
                    if x.size != a.size and x.size != 1:
                        raise ValueError(f"{self.function.name()}: an argument of {x.size} numbers where "
                                         f"{a.size} are expected")
                    a[:] = x.ravel(order="F") if x.size == a.size else x.item()
                run()
                if buffer.ret() == 0:
                    self._local.last = buffer
                    return tuple(a.copy() if found is None else _scattered(a, found, r * c)
                                 for a, found, (r, c) in zip(outs, self.found_out, self.shapes_out))
        self._local.last = None
        outs = self.function.call([np.asarray(x, dtype=float) for x in args])  # says what went wrong
        return tuple(np.asarray(o.full()).ravel(order="F") for o in outs)

    def scalar(self, *args) -> float:
        """The first output's first entry at numeric arguments, as :meth:`values`: a scalar
        Function's value (the ground level, an activity margin)."""
        return float(self.values(*args)[0][0])

    def named(self, **inputs) -> dict[str, np.ndarray]:
        """A call by input names (the others at their defaults), as :meth:`values`: the outputs
        by name, flattened (an ``nlpsol``'s ``x``, ``lam_g``..., an integrator's ``xf``)."""
        args = [inputs.pop(name) if name in inputs else self.function.default_in(i)
                for i, name in enumerate(self.names_in)]
        if inputs:
            raise TypeError(f"{self.function.name()} has no input named {', '.join(sorted(inputs))}")
        return dict(zip(self.names_out, self.values(*args)))

    def stats(self) -> dict:
        """The statistics of the last call (made through its buffer, or by the Function)."""
        last = getattr(self._local, "last", None)
        return last.stats() if last is not None else self.function.stats()


def _scattered(nonzeros: np.ndarray, found: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros(size)
    out[found] = nonzeros
    return out


_MAPPED: dict[tuple[int, int], tuple[ca.Function, Evaluator]] = {}
_NUMERIC: dict[int, tuple[ca.Function, Evaluator]] = {}


def numeric(function: ca.Function) -> Evaluator:
    """``function`` as an :class:`Evaluator`, built once per function: for calls on numbers
    (``numeric(f).values(x, P)``)."""
    key = id(function)
    if key not in _NUMERIC:
        if len(_NUMERIC) > 4096:
            _NUMERIC.clear()
        _NUMERIC[key] = (function, Evaluator(function))  # the Function is kept: its id stays its own
    return _NUMERIC[key][1]


def mapped(function: ca.Function, n: int) -> Evaluator:
    """``function.map(n)`` as an :class:`Evaluator`, built once per function and ``n``
    (evaluating a Function on many columns at once is how numbers are vectorized here)."""
    key = (id(function), n)
    if key not in _MAPPED:
        if len(_MAPPED) > 4096:  # sizes vary with the data: keep the cache bounded
            _MAPPED.clear()
        _MAPPED[key] = (function, Evaluator(function.map(n)))  # the Function is kept: its id stays its own
    return _MAPPED[key][1]
