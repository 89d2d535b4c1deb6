# %% [markdown]
# # Sensitivity of Fmax to the bond parameters
#
# The smoothed model (damage ramp of width `break_width`, compliant cell contacts, projected
# Jacobi: a differentiable, non-chaotic discrete dynamics; see `jaxcrush/run/gradients.py`)
# gives dFmax/dp by automatic differentiation: forward mode for a few scalars over an
# ensemble of contact angles and replicates, reverse mode for a per-bond map. Set
# `JAXCRUSH_SMALL=1` for a tiny grid (the test suite does).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

import jaxcrush as jc

SMALL = os.environ.get("JAXCRUSH_SMALL") == "1"
N, SEEDS = (24, [0]) if SMALL else (300, [0, 1, 2])
ALPHAS_DEG = [0, 30] if SMALL else [0, 15, 30, 45, 60]
SMOOTH = dict(bond_breakage="smooth", contact_stiffness=100.0, bond_damping="explicit",
              solver=jc.Solver(method="jacobi", max_iter=30))

# %% [markdown]
# ## dFmax/dsigma_r and dFmax/dk* against alpha (forward mode, one ensemble call)
# Elasticities `p/Fmax dFmax/dp` of the first peak. On a box pressed on its faces the
# strengths' sum to ~1 and the stiffnesses' to ~0 (quasi-static scaling,
# `tests/test_gradients.py`); on the cylinder the wall points close one after the other at
# their initial gaps, a length that does not scale with the strength, and both sums differ.

# %%
members = [jc.Member(jc.tessellate_cylinder(N, seed=s), jc.Scene.three_contacts(np.radians(a), **SMOOTH),
                     label={"alpha_deg": a, "seed": s})
           for a in ALPHAS_DEG for s in SEEDS]
wrt = ("sigma_n", "sigma_t", "k_n", "k_t")
sens = jc.ensemble_fmax_and_grad(members, wrt=wrt)
params = jc.Params()
elasticity = {k: np.array([getattr(params, k) * m.grad[k] / m.fmax for m in sens.members]).reshape(
    len(ALPHAS_DEG), len(SEEDS)) for k in wrt}
for k, e in elasticity.items():
    print(k, np.round(e.mean(axis=1), 3))

# %%
fig, ax = plt.subplots()
for k, e in elasticity.items():
    ax.errorbar(ALPHAS_DEG, e.mean(axis=1), yerr=e.std(axis=1), marker="o", capsize=3, label=k)
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("alpha (degrees)")
ax.set_ylabel("(p / Fmax) dFmax/dp")
ax.set_title(f"N = {N}, {len(SEEDS)} replicates, smoothed case A")
ax.legend()

# %% [markdown]
# ## Which bonds control the strength (reverse mode, one backward pass)
# `sigma_r,i dFmax/dsigma_r,i` for every bond i of one grain under diametral loading, drawn at
# the bond's face centre on the cross-section, with the bonds that break first circled.

# %%
grain = jc.tessellate_cylinder(N, seed=SEEDS[0])
scene = jc.Scene.diametral("A", **SMOOTH)
bond_map = jc.fmax_and_grad(grain, scene, wrt=("sigma_n", "sigma_t"), mode="reverse", per_bond=("sigma_n", "sigma_t"))
strength_map = params.sigma_n * bond_map.grad["sigma_n"] + params.sigma_t * bond_map.grad["sigma_t"]
run = jc.simulate(grain, scene, progress=False)
order = np.argsort(np.where(run.bond_break_step >= 0, run.bond_break_step, np.iinfo(np.int64).max))
first = order[: max(3, grain.n_faces // 50)]
xy = grain.face_centroid[:, :2]
fig, ax = plt.subplots(figsize=(5, 5))
points = ax.scatter(xy[:, 0], xy[:, 1], c=strength_map, s=12, cmap="viridis")
ax.scatter(xy[first, 0], xy[first, 1], s=60, facecolors="none", edgecolors="r", label="first to break")
ax.set_aspect("equal")
ax.set_xlabel("x / d")
ax.set_ylabel("y / d")
ax.legend(loc="upper right")
fig.colorbar(points, label="sigma_r,i dFmax/dsigma_r,i")
print("sum of the map / Fmax:", strength_map.sum() / bond_map.fmax)
