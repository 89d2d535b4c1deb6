"""From a tessellation and a scene to the device model: its arrays, contact points, the
stability limit and Jacobi step, and the one-pass preparation of a run."""
