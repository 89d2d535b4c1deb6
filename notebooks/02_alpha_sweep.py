# %% [markdown]
# # Fmax against the contact angle alpha, over replicate tessellations
#
# Three contacts (the top wall and two lateral walls at +-alpha from the bottom), several
# replicate grains: one ensemble call, vmapped and sharded over the devices. Set
# `JAXCRUSH_SMALL=1` for a tiny grid (the test suite does).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

import jaxcrush as jc

SMALL = os.environ.get("JAXCRUSH_SMALL") == "1"
N, SEEDS = (24, [0, 1]) if SMALL else (300, [0, 1, 2, 3])
ALPHAS_DEG = [0, 30] if SMALL else [0, 10, 20, 30, 40, 50, 60]

# %%
members = [jc.Member(jc.tessellate_cylinder(N, seed=s), jc.Scene.three_contacts(np.radians(a)),
                     label={"alpha_deg": a, "seed": s})
           for a in ALPHAS_DEG for s in SEEDS]
results = jc.simulate_ensemble(members, max_displacement=5e-4 if SMALL else 6e-3, progress=False)
fmax = np.array([r.fmax for r in results]).reshape(len(ALPHAS_DEG), len(SEEDS))
print(np.round(fmax, 6))

# %%
fig, ax = plt.subplots()
ax.errorbar(ALPHAS_DEG, fmax.mean(axis=1), yerr=fmax.std(axis=1), marker="o", capsize=3)
ax.set_xlabel("alpha (degrees)")
ax.set_ylabel("Fmax / (k* d^2)")
ax.set_title(f"N = {N}, {len(SEEDS)} replicates, case A")
