"""The contact solve as one fused CPU kernel (``Solver.kernel``): an XLA FFI custom call.

The XLA:CPU program of the solver's loop makes some 30-40 passes over row-sized arrays per
iteration and cannot be fused further from JAX operations (benchmarks/RESULTS.md, "Cost of a
solver iteration"); ``contact_kernel.cc`` makes one: per iteration, the cell velocities, one
sweep over the face rows in blocks of ``LANES`` (every point's projected step, the bond dashpot
rows, APGD's extrapolation, each face's impulses on its two cells), one over the wall rows,
and the sum onto the cells, in the order of operations of ``dynamics.solver`` (the iterates
agree to round-off: tests/test_solver_reference.py). Methods: APGD with the per-point restart
and projected Jacobi, a fixed iteration count (``tol = 0``), float64, 1, 3 or 4 points per
face; ``unsupported`` names what it does not cover. With ``Solver(coefficients="float32")`` it
stores the rows' coefficients in float32 (the solver has rounded them: ``dynamics.solver``)
and reads half the bytes per iteration.

It is compiled on first use with the host's C++ compiler (``$CXX``, else ``c++``) against
jaxlib's FFI headers, one shared library per row layout (frictional or not, points per face,
dashpot rows, compliant contacts, the coefficients' precision), for this CPU (``-march=native``), into
``$JAXCRUSH_KERNEL_CACHE`` (default ``~/.cache/jaxcrush/kernels``), keyed by the source, the
flags, the compiler, jaxlib and the CPU; later processes load it. Values only: derivatives
pass through the XLA iterations (``dynamics.solver``). vmapped members are solved one after
the other by the same call (each member's rows fit the caches; a member-interleaved batch
does not pay on the CPU: benchmarks/RESULTS.md).
"""

from __future__ import annotations

import ctypes
import fcntl
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import vec

__all__ = ["KernelUnavailable", "LANES", "available", "solve", "unsupported"]

# Rows per block (the kernel's L): the SIMD lanes, two AVX2 vectors of float64.
LANES = 8
POINTS_PER_FACE = (1, 3, 4)
_SOURCE = Path(__file__).with_name("contact_kernel.cc")
# No fused multiply-adds (the XLA program has none: the iterates then agree to round-off);
# no trapping math or errno, so that the branch-free selects and square roots vectorise.
_FLAGS = ("-O3", "-march=native", "-std=c++17", "-fopenmp-simd", "-ffp-contract=off", "-fno-math-errno",
          "-fno-trapping-math", "-shared", "-fPIC", "-w")


class KernelUnavailable(RuntimeError):
    """The kernel cannot be built or loaded here (no C++ compiler, a failed build)."""


def unsupported(scene) -> str | None:
    """Why the kernel cannot run ``scene``'s solve (a sentence naming the setting), or None."""
    solver = scene.solver
    if solver.method not in ("apgd", "jacobi"):
        return f"solver method {solver.method!r} (the kernel runs 'apgd' and 'jacobi')"
    if solver.method == "apgd" and solver.restart != "point":
        return f"APGD restart {solver.restart!r} (the kernel runs 'point')"
    if solver.tol > 0:
        return f"solver tol {solver.tol!r} (the kernel runs a fixed count, tol = 0)"
    if scene.points_per_face not in POINTS_PER_FACE:
        return f"points_per_face {scene.points_per_face!r} (the kernel runs {POINTS_PER_FACE})"
    if jnp.dtype(scene.dtype) != jnp.float64:
        return f"dtype {scene.dtype!r} (the kernel runs float64)"
    return None


def _cache_dir() -> Path:
    root = os.environ.get("JAXCRUSH_KERNEL_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "jaxcrush" / "kernels"


def _cpu_id() -> str:
    """What ``-march=native`` compiles for: the CPU's model and instruction-set flags."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.machine() + platform.processor()
    keep = [line for line in lines if line.startswith(("model name", "flags", "Features"))]
    return platform.machine() + "".join(sorted(set(keep)))


def _compiler() -> str:
    cxx = os.environ.get("CXX", "c++")
    if shutil.which(cxx) is None:
        raise KernelUnavailable(f"no C++ compiler {cxx!r} on PATH (set CXX, or Solver(kernel='xla'))")
    return cxx


@functools.lru_cache(maxsize=None)
def _target(variant: tuple) -> str:
    """Build (or load) the variant ``(mf, k, nd, mw, comp, geo32)`` and register it; its FFI target name."""
    cxx = _compiler()
    defines = tuple(f"-DJAXCRUSH_{name}={value}" for name, value in zip(("MF", "K", "ND", "MW", "COMP", "GEO32"), variant))
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout
    key = hashlib.sha256("\0".join([_SOURCE.read_text(), " ".join(_FLAGS + defines), version, jax.__version__,
                                    _cpu_id()]).encode()).hexdigest()[:16]
    name = "jaxcrush_contact_" + "_".join(str(v) for v in variant)
    folder = _cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    library = folder / f"{name}_{key}.so"
    with open(folder / f"{name}_{key}.lock", "w") as lock:
        # Processes starting together (a worker pool) build it once.
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not library.exists():
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                built = Path(tmp) / library.name
                command = [cxx, *_FLAGS, *defines, f"-I{jax.ffi.include_dir()}", str(_SOURCE), "-o", str(built)]
                run = subprocess.run(command, capture_output=True, text=True)
                if run.returncode != 0:
                    raise KernelUnavailable(f"building the contact kernel failed ({' '.join(command)}):\n{run.stderr[-2000:]}")
                os.replace(built, library)
    if name not in _REGISTERED:
        handle = ctypes.CDLL(str(library))
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(handle.JaxcrushContactSolve), platform="cpu")
        _REGISTERED.add(name)
    return name


_REGISTERED: set = set()


def available(scene, contacts) -> tuple[bool, str]:
    """``(True, "")`` when the kernel can run ``scene``'s solve of ``contacts`` here (building
    it if needed), else ``(False, why)``."""
    why = unsupported(scene)
    if why is not None:
        return False, why
    try:
        _target(_variant(contacts, scene.solver.coefficients))
    except KernelUnavailable as error:
        return False, str(error)
    return True, ""


def _variant(contacts, coefficients) -> tuple:
    """``(mf, k, nd, mw, comp, geo32)``: the row layout of a step's problem (static shapes) and
    whether the coefficients are stored in float32 (``Solver.coefficients``)."""
    nd = 0 if contacts.dashpots is None else len(contacts.dashpots.frame)
    return (len(contacts.face_frame), contacts.face_gap.shape[1], nd, len(contacts.wall_frame),
            int(contacts.face_compliance is not None), int(coefficients == "float32"))


def _blocks(channels, rows):
    """``[blocks, C, LANES]`` of ``channels`` (each ``[rows]``), the rows padded with zeros."""
    x = jnp.stack([jnp.broadcast_to(c, (rows,)) for c in channels]) if channels else jnp.zeros((0, rows))
    blocks = -(-rows // LANES)
    x = jnp.pad(x, ((0, 0), (0, blocks * LANES - rows)))
    return x.reshape(x.shape[0], blocks, LANES).transpose(1, 0, 2)


def _rows(x, rows):
    """The inverse of ``_blocks``: ``[C, rows]``."""
    return x.transpose(1, 0, 2).reshape(x.shape[1], -1)[:, :rows]


def _index(index, rows):
    blocks = -(-rows // LANES)
    return jnp.pad(index.astype(jnp.int32), (0, blocks * LANES - rows))


def _face_channels(data, mf, k, nd, comp):
    """The face blocks' channels in the kernel's ``FaceLayout`` order, each ``[b]``."""
    c = data["contacts"]
    b = c.face_gap.shape[0]

    def points(x):  # [b, k] (or broadcastable) -> k channels
        x = jnp.broadcast_to(x, (b, k))
        return [x[:, j] for j in range(k)]

    out = [c.face_frame[m][i] for m in range(mf) for i in range(3)]
    out += [ch for s in (0, 1) for m in range(mf) for i in range(3) for ch in points(c.face_ang[s][m][i])]
    out += points(data["face_bias"]) + points(c.face_rho) + points(data["face_active"].astype(c.face_gap.dtype))
    if comp:
        out += points(c.face_compliance)
    out.append(jnp.broadcast_to(data["mu_cells"], (b,)))
    if nd:
        d = c.dashpots
        out += [d.frame[m][i] for m in range(nd) for i in range(3)]
        out += [d.ang[s][m][i] for s in (0, 1) for m in range(nd) for i in range(3)]
        out += [d.rho[m] for m in range(nd)] + [d.decay[m] for m in range(nd)] + [d.mask.astype(c.face_gap.dtype)]
    return out


def _wall_channels(data, mw):
    """The wall blocks' channels in the kernel's ``WallLayout`` order, each ``[w]``."""
    c = data["contacts"]
    w = c.wall_gap.shape[0]
    out = [c.wall_frame[m][i] for m in range(mw) for i in range(3)]
    out += [c.wall_ang[m][i] for m in range(mw) for i in range(3)]
    out += [jnp.broadcast_to(x, (w,)) for x in (data["wall_bias"], c.wall_speed, c.wall_rho,
                                                data["wall_active"].astype(c.wall_gap.dtype), data["mu_walls"])]
    return out


def solve(scene, data, start, velocities):
    """``(impulses, iterations, residual)`` of the scene's fixed-count solve by the kernel, like
    ``dynamics.solver._iterate`` (values only; no derivative rule). ``data`` is the solver's
    problem (``solve_contacts``), ``start`` its masked warm start, ``velocities(data, impulses)``
    the ``[n, 6]`` cell velocities of impulses."""
    mf, k, nd, mw, comp, geo32 = variant = _variant(data["contacts"], scene.solver.coefficients)
    model, c = data["model"], data["contacts"]
    b, w = c.face_gap.shape[0], c.wall_gap.shape[0]
    dtype = data["v6_free"].dtype
    geo = jnp.float32 if geo32 else dtype  # exact: the solver has rounded the coefficients
    cell = jnp.concatenate([data["v6_free"], data["inv_mass"],
                            jnp.stack([x for row in vec.rows(data["inv_inertia"]) for x in row], axis=1)], axis=1)
    v0 = jnp.pad(velocities(data, start), ((0, 0), (0, 2)))
    face_start = [start[0][m][:, j] for m in range(mf) for j in range(k)]
    bond_start = [start[2][m] for m in range(nd)]
    wall_start = [start[1][m] for m in range(mw)]
    args = (_index(model.bond_cells[:, 0], b), _index(model.bond_cells[:, 1], b), _index(model.wall_cell, w),
            cell, v0, _blocks([jnp.asarray(x, geo) for x in _face_channels(data, mf, k, nd, comp)], b),
            _blocks([jnp.asarray(x, geo) for x in _wall_channels(data, mw)], w),
            _blocks(face_start, b), _blocks(bond_start, b), _blocks(wall_start, w))
    shapes = [args[7].shape, args[8].shape, args[9].shape]
    out_types = [jax.ShapeDtypeStruct(s, dtype) for s in shapes * 2]
    call = jax.ffi.ffi_call(_target(variant), out_types, vmap_method="expand_dims")
    pf, pd, pw, df, dd, dw = call(*args, iters=np.int64(scene.solver.max_iter),
                                  apgd=np.int64(scene.solver.method == "apgd"))

    def unpack(face, bond, wall):
        out = (_rows(face, b).reshape(mf, k, b).transpose(0, 2, 1), _rows(wall, w))
        return out + ((_rows(bond, b),) if nd else ())

    impulses, change = unpack(pf, pd, pw), unpack(df, dd, dw)
    tiny = jnp.finfo(dtype).tiny
    residual = jnp.sqrt(sum(jnp.sum(d**2) for d in change) / (sum(jnp.sum(p**2) for p in impulses) + tiny))
    return impulses, jnp.asarray(scene.solver.max_iter, jnp.int32), residual
