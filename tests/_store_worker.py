"""Subprocess of tests/test_store.py: ``writer PATH`` stores members in a loop (to be killed);
``run PATH`` runs a checkpointed simulation (to be killed and resumed)."""

import sys

import jaxcrush as jc
from jaxcrush.io.store import write_members

RUN = dict(max_displacement=1.2e-3, stop_after_peak=None, records_per_chunk=2, progress=False)


def small_run(**extra):
    tess = jc.tessellate_cylinder(40, seed=3)
    return tess, jc.simulate(tess, jc.Scene.diametral("A"), **RUN, **extra)


if __name__ == "__main__":
    mode, path = sys.argv[1], sys.argv[2]
    if mode == "writer":
        tess, res = small_run(max_steps=50)
        member = jc.Member(tess, jc.Scene.diametral("A"), label={"seed": 3})
        for i in range(10_000):
            write_members(path, [(f"m{i:05d}", member, res)])
    else:
        small_run(checkpoint=path, checkpoint_every=1)
