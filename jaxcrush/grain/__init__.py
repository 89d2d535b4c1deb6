"""The grain (host, numpy/scipy): domains, seeds, the Voronoi tessellation, polygon geometry,
fragments of a broken grain. Internal: the public names are re-exported by ``jaxcrush``."""
