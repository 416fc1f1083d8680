"""Compiled OCP solvers, cached across processes.

An OCP's NLP (:class:`ratetable.profiles.ocp.ShootingProblem`) is first
solved by IPOPT over CasADi's virtual machine.  Its C code (the NLP's
functions and their derivatives, ``Function.generate_dependencies``) is
compiled once per problem *structure* into a shared library, and every later
solve of that structure, in this process and in later ones, loads it
(``nlpsol(..., "lib.so")``): the same arithmetic, bit for bit in the
measured cases, at about a tenth of the function-evaluation time.

The numeric helpers around the solves (inverse dynamics, the model's
acceleration, jerk and derivatives, the flip density: SX functions mapped
over thousands of columns per request, :func:`ratetable.profiles.inverse.mapped`)
go through the same cache, one library per function (:class:`CachedFunction`,
:func:`fast`; ``casadi.external``), with the same key, locks and modes.
Their values are the virtual machine's bit for bit (tested); the gain is
small (1.1-1.45x measured: these maps were dominated by the broadcast of the
parameter vector, which the maps now take once).

IPOPT's options are not part of the library: :meth:`CachedSolver.current` with option overrides
gives the same NLP under other options (the profile OCPs' cold starts use another barrier oracle than
their warm starts), loaded once from the library (milliseconds) or, before it exists, built in the
virtual machine.

Where
-----
``$RATETABLE_CACHE_DIR/ocp`` if that variable is set, else
``$XDG_CACHE_HOME/ratetable/ocp``, else ``~/.cache/ratetable/ocp``.  One file
``<key>.so`` per structure; delete the directory to clear it.

Key
---
SHA-256 of the serialised NLP (:meth:`casadi.Function.serialize` of
``(x, p) -> (f, g)``: ``N``, substeps, limit families, the plant's
parameter values, folded into the graph as constants, all change it) and of
the derivative functions given to ``nlpsol`` (``grad_f``, ``jac_g``,
``hess_lag``; :class:`CachedSolver`: they are generated into the library
beside ``generate_dependencies``' code, which leaves them out), the
CasADi version, the compiler's ``--version`` line and its flags, and
:data:`FORMAT`.  A changed problem or toolchain gets a new key; an entry is
never reused for anything else (stale entries are only unused files).

Concurrency
-----------
A writer compiles into a private temporary directory inside the cache
directory and publishes with :func:`os.replace` (atomic on one file
system), so a reader sees a whole library or none.  ``<key>.lock``
(created exclusively, holding the writer's process id) says that a
compilation is under way: another process then waits for the library instead
of compiling it again; a lock whose process is gone or older than
:data:`STALE_LOCK` seconds (a writer that died) is taken over.  The cache
directory is meant to be local to the machine (process ids are).

Modes (``RATETABLE_OCP_COMPILE``)
---------------------------------
``background`` (default): the compiler runs as a detached child process
(it publishes the library itself, so it outlives a short process such as
one ``ratetable profile`` call) while solves go on in the virtual machine;
the compiled solver is used from the first solve after it is ready.  ``wait``: the first solve of a structure
waits for the compiler.  ``off``: never compile (nor load).
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from ratetable.errors import ConfigError

__all__ = ["cache_dir", "compile_mode", "CachedSolver", "CachedFunction", "get_solver", "fast", "FORMAT", "CFLAGS", "STALE_LOCK"]

#: Bumped when the way a library is produced changes.
FORMAT = "ocp-2"
#: Compiler flags (-O1: measured 10x faster evaluations than the virtual machine; -O2 compiles longer).
CFLAGS = ("-shared", "-fPIC", "-O1")
#: Seconds after which another process's compile lock counts as abandoned.
STALE_LOCK = 1800.0
#: Environment variables.
ENV_DIR, ENV_MODE, ENV_CC = "RATETABLE_CACHE_DIR", "RATETABLE_OCP_COMPILE", "CC"
MODES = ("background", "wait", "off")


def cache_dir() -> Path:
    """The directory of compiled OCP solvers (see module docstring); not created here."""
    root = os.environ.get(ENV_DIR)
    if root:
        return Path(root) / "ocp"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "ratetable" / "ocp"


def compile_mode() -> str:
    mode = os.environ.get(ENV_MODE, "background")
    if mode not in MODES:
        raise ConfigError(f"environment variable {ENV_MODE}={mode!r}: expected one of {', '.join(MODES)}")
    return mode


_CC_VERSION: dict[str, str | None] = {}


def _compiler() -> tuple[str, str] | None:
    """(compiler, its --version line), or None when there is none."""
    cc = os.environ.get(ENV_CC, "gcc")
    if cc not in _CC_VERSION:
        path = shutil.which(cc)
        line = None
        if path is not None:
            out = subprocess.run([path, "--version"], capture_output=True, text=True, check=False)
            line = out.stdout.splitlines()[0] if out.returncode == 0 and out.stdout else None
        _CC_VERSION[cc] = line
    line = _CC_VERSION[cc]
    return None if line is None else (cc, line)


def function_key(fn: ca.Function | list[ca.Function], cc_line: str) -> str:
    """Hash of a function's graph (or several functions') and the toolchain (see module docstring)."""
    h = hashlib.sha256()
    for part in (FORMAT, ca.__version__, cc_line, " ".join(CFLAGS)):
        h.update(part.encode() + b"\0")
    for f in fn if isinstance(fn, list) else [fn]:
        h.update(f.serialize().encode() + b"\0")
    return h.hexdigest()[:32]


def structure_key(nlp: dict, cc_line: str) -> str:
    """Hash of the NLP's graph (``(x, p) -> (f, g)``) and the toolchain."""
    return function_key(ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]), cc_line)


def _lock_alive(lock: Path) -> bool:
    """Whether ``lock`` belongs to a compilation under way: younger than STALE_LOCK, its process alive."""
    try:
        age = time.time() - lock.stat().st_mtime
        text = lock.read_text().split()
    except FileNotFoundError:
        return False
    if not text or not text[0].isdigit():
        return age < 10.0  # a writer between its exclusive open and its write
    pid = int(text[0])
    if age >= STALE_LOCK:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: The solver whose compilation this process runs (one at a time: each compiler takes a core and ~300 MB).
_COMPILING: list = []


class _Cached:
    """A compiled library for one CasADi object, from the cache or compiled (see module docstring).

    Subclasses say what the virtual-machine object is (``self.vm``), how its C code is written
    (:meth:`_generate`) and how the library is loaded (:meth:`_open`).  ``current()`` returns the
    object to call (it also collects a finished background compilation); ``source`` is ``'vm'``,
    ``'cache'`` (loaded from the cache directory) or ``'compiled'`` (compiled by this process).
    """

    def _setup(self, graph: ca.Function) -> None:
        self.compiled = None
        self.source = "vm"
        self.compile_time = None
        self.mode = compile_mode()
        self._job = None
        self.path = self.lock = None
        if self.mode == "off":
            return
        cc = _compiler()
        if cc is None:
            warnings.warn(f"no C compiler {os.environ.get(ENV_CC, 'gcc')!r} found: the profile OCPs run in "
                          f"CasADi's virtual machine (about 10x slower); set {ENV_CC} or {ENV_MODE}=off",
                          RuntimeWarning, stacklevel=4)
            self.mode = "off"
            return
        self._cc = cc[0]
        d = cache_dir()
        key = function_key(graph, cc[1])
        self.path, self.lock = d / f"{key}.so", d / f"{key}.lock"
        if self.path.exists():
            self._load("cache")
            return
        d.mkdir(parents=True, exist_ok=True)
        self._try_start()
        if self.mode == "wait":
            self._wait()

    def _try_start(self) -> None:
        """Start compiling unless this process compiles another problem or another process compiles this one."""
        if self.mode == "background" and _COMPILING and _COMPILING[0] is not self:
            job = _COMPILING[0]._job
            if job is not None and job.poll() is None:
                return  # tried again at the next current()
            _COMPILING[0].current()  # collect it
        if self._job is None and not self.path.exists() and self._take_lock():
            self._start()

    # --- compilation -----------------------------------------------------------------------
    def _take_lock(self) -> bool:
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if _lock_alive(self.lock):
                    return False  # another process compiles it
                self.lock.unlink(missing_ok=True)  # abandoned
                continue
            os.write(fd, f"{os.getpid()}\n".encode())
            os.close(fd)
            return True
        return False

    def _start(self) -> None:
        self._tmp = Path(tempfile.mkdtemp(prefix=self.path.stem + ".", dir=self.path.parent))
        self._t0 = time.perf_counter()
        cwd = os.getcwd()
        try:  # CasADi's code generators write into the working directory
            os.chdir(self._tmp)
            c_files = self._generate("ocp_nlp.c")
        finally:
            os.chdir(cwd)
        q = {k: shlex.quote(str(v)) for k, v in {"tmp": self._tmp, "so": self._tmp / "ocp_nlp.so",
                                                 "out": self.path, "lock": self.lock,
                                                 "log": self._tmp / "cc.log"}.items()}
        q["c"] = " ".join(shlex.quote(str(self._tmp / c)) for c in c_files)
        # the compiler runs detached and publishes the library itself (rename: atomic), so a short-lived
        # process (a CLI call) still leaves it in the cache; the lock holds the compiler's shell's pid
        script = (f"{shlex.quote(self._cc)} {' '.join(CFLAGS)} -o {q['so']} {q['c']} -lm > {q['log']} 2>&1 "
                  f"&& mv -f {q['so']} {q['out']} && rm -rf {q['tmp']}; rc=$?; rm -f {q['lock']}; exit $rc")
        _COMPILING[:] = [self]
        self._job = subprocess.Popen(["sh", "-c", script], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        self.lock.write_text(f"{self._job.pid}\n")

    def _finish(self) -> None:
        rc = self._job.wait()
        self._job = None
        if _COMPILING and _COMPILING[0] is self:
            _COMPILING.clear()
        if rc != 0 or not self.path.exists():
            warnings.warn(f"compiling the profile OCP failed ({self._cc}, exit {rc}; log {self._tmp / 'cc.log'}): "
                          "it keeps running in CasADi's virtual machine", RuntimeWarning, stacklevel=4)
            self.mode = "off"
            return
        self.compile_time = time.perf_counter() - self._t0
        self._load("compiled")

    def _wait(self) -> None:
        if self._job is not None:
            self._finish()
            return
        # another process holds the lock: wait for its library (or for the lock to go stale)
        while not self.path.exists():
            if not _lock_alive(self.lock):
                self.lock.unlink(missing_ok=True)
                if self._take_lock():
                    self._start()
                    self._finish()
                    return
            time.sleep(0.2)
        self._load("cache")

    def _load(self, source: str) -> None:
        self.compiled, self.source = self._open(str(self.path)), source

    # -------------------------------------------------------------------------------------------
    def current(self):
        """The solver to use now: compiled when available, else the virtual machine's."""
        if self.compiled is None and self.mode != "off":
            if self._job is not None:
                if self._job.poll() is not None:
                    self._finish()
            elif self.path is not None and self.path.exists():
                self._load("cache")
            elif self.path is not None:
                self._try_start()
        return self.compiled if self.compiled is not None else self.vm


class CachedSolver(_Cached):
    """IPOPT on one NLP: the virtual-machine solver until the compiled one is available.

    ``derivatives``: optional ``nlpsol`` options ``grad_f``, ``jac_g``, ``hess_lag`` (functions named
    ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``, :mod:`ratetable.profiles.ocp_derivatives`).
    ``generate_dependencies`` leaves such user functions out of its C code, so they are generated into a
    second C file of the same library, where ``nlpsol(..., "lib.so")`` finds them by name; they are part
    of the key.  ``current(options)``: the same NLP under IPOPT option overrides (a variant, kept).
    """

    def __init__(self, nlp: dict, opts: dict, derivatives: dict | None = None):
        self.opts = {**opts, "expand": False}
        self.nlp = nlp
        self.derivatives = dict(derivatives or {})
        self.vm = ca.nlpsol("ocp", "ipopt", nlp, {**self.opts, **self.derivatives})
        self._variants: dict = {}
        graph = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
        self._setup([graph] + [self.derivatives[k] for k in sorted(self.derivatives)])

    def current(self, options: dict | None = None):
        """The solver to use now; with ``options``, the same NLP under these option overrides.

        A variant is made at its first use and kept: from the compiled library when it is available (a
        load, milliseconds), else in the virtual machine (built like the default one, ~0.5 s).
        """
        base = super().current()
        if not options:
            return base
        key = ("compiled" if base is self.compiled else "vm", tuple(sorted(options.items())))
        solver = self._variants.get(key)
        if solver is None:
            opts = {**self.opts, **options}
            solver = (self._open(str(self.path), opts) if key[0] == "compiled"
                      else ca.nlpsol("ocp", "ipopt", self.nlp, {**opts, **self.derivatives}))
            self._variants[key] = solver
        return solver

    def _generate(self, c_file: str) -> list[str]:
        self.vm.generate_dependencies(c_file)
        if not self.derivatives:
            return [c_file]
        d_file = c_file.replace(".c", "_derivatives.c")
        gen = ca.CodeGenerator(d_file, {"with_header": False})
        for k in sorted(self.derivatives):
            gen.add(self.derivatives[k])
        gen.generate()
        return [c_file, d_file]

    def _open(self, path: str, opts: dict | None = None):
        solver = ca.nlpsol("ocp", "ipopt", path, opts or self.opts)
        for name in ("x0", "p", "lbg"):
            if solver.nnz_in(name) != self.vm.nnz_in(name):
                raise RuntimeError(f"compiled OCP {path}: input {name} has {solver.nnz_in(name)} entries, "
                                   f"the problem {self.vm.nnz_in(name)}; delete the file (a hash collision?)")
        for k, fn in self.derivatives.items():
            got = solver.get_function(fn.name())
            if got.sparsity_out(got.n_out() - 1) != fn.sparsity_out(fn.n_out() - 1):
                raise RuntimeError(f"compiled OCP {path}: {fn.name()} has another sparsity than the problem's "
                                   f"{k}; delete the file")
        return solver


class CachedFunction(_Cached):
    """One SX function (``fn``): its C code compiled and loaded as ``casadi.external``, same inputs and outputs.

    For the numeric helpers around the OCPs (inverse dynamics, the model's acceleration and jerk, the
    flip's density, ...), evaluated over thousands of columns per request: a map over the compiled
    function evaluates the same operations in the same order, so the values are the virtual machine's
    (equal bit for bit in the tests, ``tests/profiles/test_ocp_cache.py``).
    """

    def __init__(self, fn: ca.Function):
        if not fn.is_a("SXFunction"):
            raise TypeError(f"CachedFunction compiles SX functions only, got {fn.class_name()} {fn.name()!r}")
        self.vm = fn
        self._setup(fn)

    def _generate(self, c_file: str) -> list[str]:
        self.vm.generate(c_file, {"with_header": False})
        return [c_file]

    def _open(self, path: str):
        ext = ca.external(self.vm.name(), path)
        for k in range(self.vm.n_in()):
            if ext.sparsity_in(k) != self.vm.sparsity_in(k):
                raise RuntimeError(f"compiled function {path}: input {k} of {self.vm.name()!r} has another "
                                   "shape than the function's; delete the file (a hash collision?)")
        return ext


def get_solver(nlp: dict, opts: dict, derivatives: dict | None = None) -> CachedSolver:
    return CachedSolver(nlp, opts, derivatives)


_FUNCTIONS: dict = {}


def fast(fn: ca.Function) -> ca.Function:
    """``fn`` compiled when it can be (an SX function, a compiler, mode not ``off``), else ``fn`` itself.

    One :class:`CachedFunction` per function object per process; in ``background`` mode ``fn`` is
    returned until its library is ready (the same values).
    """
    if not fn.is_a("SXFunction") or compile_mode() == "off":
        return fn
    cf = _FUNCTIONS.get(fn)
    if cf is None:
        cf = _FUNCTIONS[fn] = CachedFunction(fn)
    return cf.current()
