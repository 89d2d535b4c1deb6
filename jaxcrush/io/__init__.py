"""Files: scene and params as plain data, atomic writes, the HDF5 store, VTU/XDMF export and
figures. Never imports ``run`` or ``study``."""
