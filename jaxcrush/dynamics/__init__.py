"""The device core (pure JAX: jit, vmap, grad): small-vector algebra, rotations, the state,
bonds, contacts, implicit dashpots, the contact solver, one Moreau-Jean step and the scan of
records. Imports nothing else of the package."""
