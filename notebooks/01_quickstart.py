# %% [markdown]
# # jaxcrush quickstart: one diametral crushing test
#
# A cylindrical grain cut into rigid Voronoi cells glued by brittle cohesive bonds, pressed
# between two walls (the paper's case A). Set `JAXCRUSH_SMALL=1` for a grain that runs in
# seconds (the test suite does).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

import jaxcrush as jc

SMALL = os.environ.get("JAXCRUSH_SMALL") == "1"
N = 40 if SMALL else 500

# %% [markdown]
# The grain: N random seeds in the paper's 290-sided prism (d = 1, thickness 0.5).

# %%
tess = jc.tessellate_cylinder(N, seed=0)
print(f"{tess.n_cells} cells, {tess.n_faces} bonds, total volume {tess.volume.sum():.4f}")

# %% [markdown]
# One run to the force drop: the top wall moves down at V = 1e-4 d/tau.

# %%
result = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=1.5e-3 if SMALL else 4e-3, progress=False)
print(f"{result.status}: Fmax = {result.fmax:.4g} k* d^2 at delta_crit = {result.delta_crit:.3g} d, "
      f"{result.steps} steps in {result.wall_time:.1f} s")

# %%
fig, ax = plt.subplots()
for i, name in enumerate(result.wall_names):
    ax.plot(result.top_displacement, result.wall_normal_force[:, i], label=name)
ax.set_xlabel("top-wall displacement / d")
ax.set_ylabel("force / (k* d^2)")
ax.legend()

# %% [markdown]
# The crack in 3D: the broken faces (their polygons), seen from an angle. `crack_surface`
# gives the same faces as a mesh for ParaView.

# %%
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

broken = np.flatnonzero(result.bond_break_step >= 0)
off = tess.face_vertex_offsets
polygons = [tess.face_vertices[off[f]:off[f + 1]] for f in broken]
fig = plt.figure()
ax3 = fig.add_subplot(projection="3d")
ax3.add_collection3d(Poly3DCollection(polygons, facecolor="C3", edgecolor="k", linewidth=0.2, alpha=0.8))
ax3.set(xlim=(-0.5, 0.5), ylim=(-0.5, 0.5), zlim=(-0.25, 0.25), xlabel="x", ylabel="y", zlabel="z")
print(f"{len(broken)} broken bonds; fragments above 10 % of the mass: "
      f"{jc.fragments(tess, result.bond_break_step < 0).main()}")

# %% [markdown]
# Your own loop: `jc.init` builds the model, the parameters and the grain at rest, and
# `jc.step` advances a state by one time step, a pure function to jit, `lax.scan`, vmap or
# differentiate (here: 50 steps of the diametral test and the top wall's force).

# %%
import jax

scene = jc.Scene.diametral("A")
model, params, state = jc.init(tess, scene)


def advance(state, _):
    state, info = jc.step(scene, model, params, state)
    return state, info.wall_impulse[0] @ model.wall_normal[0] / model.dt


state, top_force = jax.jit(lambda s: jax.lax.scan(advance, s, None, length=50))(state)
print(f"after {int(state.step)} steps of dt = {float(model.dt):.3g}: top-wall force {float(top_force[-1]):.3g}")
