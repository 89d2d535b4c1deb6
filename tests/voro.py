"""voro++ as an independent oracle: run its command-line tool on the same seeds and domain.

Used by the tests and the tessellation benchmark; needs the ``voro++`` executable (Debian
package ``voro++``).
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import subprocess
import tempfile
import time

import numpy as np

from jaxcrush import Polytope

__all__ = ["VoroResult", "have_voro", "run_voro"]

# voro++ numbers the six container walls -1..-6 and added walls -7, -8, ...
_FIRST_WALL = -7


@dataclasses.dataclass
class VoroResult:
    """``volume [n]``; ``faces[i]``: ``{neighbour: area}`` with a seed index ``>= 0`` or a
    domain facet as ``-1 - facet``; ``seconds``: the wall time of the voro++ process."""

    volume: np.ndarray
    faces: list[dict[int, float]]
    seconds: float


def have_voro() -> bool:
    return shutil.which("voro++") is not None


def run_voro(seeds: np.ndarray, domain: Polytope) -> VoroResult:
    """Tessellate with voro++: every facet of ``domain`` is a plane wall, inside a container
    box 10 % larger than the domain's bounding box (so no container wall touches a cell)."""
    if not have_voro():
        raise FileNotFoundError("voro++ is not installed (Debian package 'voro++')")
    lo, hi = domain.bounds
    margin = 0.1 * (hi - lo)
    lo, hi = lo - margin, hi + margin
    args = []
    for nrm, off in zip(domain.normals, domain.offsets):
        args += ["-wp", *(repr(float(x)) for x in nrm), repr(float(off))]
    box = [repr(float(v)) for pair in zip(lo, hi) for v in pair]
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "seeds.txt"
        np.savetxt(path, np.c_[np.arange(len(seeds)), seeds], fmt=["%d", "%.17g", "%.17g", "%.17g"])
        t0 = time.perf_counter()
        subprocess.run(["voro++", "-c", "%i %v %s %n %f", "-o", *args, *box, str(path)],
                       check=True, capture_output=True)
        seconds = time.perf_counter() - t0
        lines = pathlib.Path(str(path) + ".vol").read_text().splitlines()
    volume = np.zeros(len(seeds))
    faces = [dict() for _ in range(len(seeds))]
    for line in lines:
        tok = line.split()
        i, m = int(tok[0]), int(tok[2])
        volume[i] = float(tok[1])
        for nb, area in zip(tok[3:3 + m], tok[3 + m:3 + 2 * m]):
            nb = int(nb)
            if _FIRST_WALL < nb < 0:
                raise RuntimeError(f"voro++ reports a container wall ({nb}) touching cell {i}")
            key = nb if nb >= 0 else -1 - (_FIRST_WALL - nb)
            faces[i][key] = faces[i].get(key, 0.0) + float(area)
    return VoroResult(volume=volume, faces=faces, seconds=seconds)
