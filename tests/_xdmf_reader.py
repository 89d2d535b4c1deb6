"""A minimal XDMF 3 reader written from the format's description (xdmf.org, "XDMF Model and
Format"), independent of jaxcrush's writer: uniform grids or a temporal collection of them, HDF
data items, a Mixed topology of triangles (4), quadrilaterals (5), polygons (3, n) and
polyhedra (16, n_faces, then n and the ids of each face)."""

import pathlib
import xml.etree.ElementTree as ET

import h5py


def _data(item, base):
    assert item.get("Format") == "HDF"
    name, dataset = item.text.strip().split(":")
    with h5py.File(base / name, "r") as f:
        data = f[dataset][()]
    dims = tuple(int(x) for x in item.get("Dimensions").split())
    assert data.shape == dims, (data.shape, dims)
    return data


def _elements(mixed):
    """Decode a Mixed array into a list of ("polygon", ids) or ("polyhedron", [ids per face])."""
    out, r = [], 0
    while r < len(mixed):
        code = int(mixed[r])
        if code in (4, 5):
            n = 3 if code == 4 else 4
            out.append(("polygon", mixed[r + 1:r + 1 + n]))
            r += 1 + n
        elif code == 3:
            n = int(mixed[r + 1])
            out.append(("polygon", mixed[r + 2:r + 2 + n]))
            r += 2 + n
        elif code == 16:
            n_faces, r = int(mixed[r + 1]), r + 2
            faces = []
            for _ in range(n_faces):
                n = int(mixed[r])
                faces.append(mixed[r + 1:r + 1 + n])
                r += 1 + n
            out.append(("polyhedron", faces))
        else:
            raise ValueError(f"element type {code}")
    return out


def read_xdmf(path):
    """``[(time or None, points, elements, {attribute name: array})]``, one entry per grid."""
    path = pathlib.Path(path)
    domain = ET.parse(path).getroot().find("Domain")
    top = domain.find("Grid")
    grids = list(top.findall("Grid")) if top.get("GridType") == "Collection" else [top]
    out = []
    for g in grids:
        time = g.find("Time")
        topo = g.find("Topology")
        assert topo.get("TopologyType") == "Mixed"
        elements = _elements(_data(topo.find("DataItem"), path.parent))
        assert len(elements) == int(topo.get("NumberOfElements"))
        points = _data(g.find("Geometry/DataItem"), path.parent)
        attrs = {a.get("Name"): _data(a.find("DataItem"), path.parent) for a in g.findall("Attribute")}
        out.append((None if time is None else float(time.get("Value")), points, elements, attrs))
    return out
