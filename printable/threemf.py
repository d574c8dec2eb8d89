"""3MF files that carry per-object print settings where PrusaSlicer reads them.

trimesh writes the 3MF core model (objects, meshes, build items); this module adds
`Metadata/Slic3r_PE_model.config`, the file PrusaSlicer writes for its projects and reads back into
each object's own settings (`<object id>` matching the model's object id, `<metadata type="object"
key value>` per setting, one `<volume firstid lastid>` spanning the object's triangles). The forks
(SuperSlicer, Orca Slicer, Bambu Studio) read the same file through their PrusaSlicer-3MF import
path; only PrusaSlicer's reading is checked here (by slicing, `tests/printable`).
"""

from __future__ import annotations

import dataclasses
import io
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

CONFIG_ENTRY = "Metadata/Slic3r_PE_model.config"
_CORE = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"


@dataclasses.dataclass(frozen=True)
class Object3MF:
    name: str
    mesh: object  # trimesh.Trimesh in the object's own coordinates (mm)
    transform: np.ndarray  # (4, 4) build item: object -> plate coordinates
    settings: dict[str, str]  # PrusaSlicer option key -> value as PrusaSlicer writes it


def _config_xml(objects: list[Object3MF], ids: dict[str, int], triangles: dict[str, int]) -> bytes:
    root = ET.Element("config")
    for obj in objects:
        node = ET.SubElement(root, "object", id=str(ids[obj.name]), instances_count="1")
        ET.SubElement(node, "metadata", type="object", key="name", value=obj.name)
        for key, value in obj.settings.items():
            ET.SubElement(node, "metadata", type="object", key=key, value=value)
        volume = ET.SubElement(node, "volume", firstid="0", lastid=str(triangles[obj.name] - 1))
        ET.SubElement(volume, "metadata", type="volume", key="name", value=obj.name)
        ET.SubElement(volume, "metadata", type="volume", key="volume_type", value="ModelPart")
    ET.indent(root, space=" ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def write_3mf(path: Path, objects: list[Object3MF]) -> None:
    """One 3MF with every object as its own model object, placed by its build transform."""
    import trimesh

    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"3MF objects need distinct names: {names}")
    scene = trimesh.Scene()
    for obj in objects:
        scene.add_geometry(obj.mesh, node_name=obj.name, geom_name=obj.name, transform=obj.transform)
    core = scene.export(file_type="3mf")
    with zipfile.ZipFile(io.BytesIO(core)) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    model = ET.fromstring(entries["3D/3dmodel.model"])
    ids, triangles = {}, {}
    for node in model.iter(f"{_CORE}object"):
        name = node.get("name")
        ids[name] = int(node.get("id"))
        triangles[name] = sum(1 for _ in node.iter(f"{_CORE}triangle"))
    missing = sorted(set(names) - set(ids))
    if missing:
        raise RuntimeError(f"trimesh's 3MF lost objects {missing}")
    entries[CONFIG_ENTRY] = _config_xml(objects, ids, triangles)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)


def read_object_settings(path: Path) -> dict[str, dict[str, str]]:
    """Object name -> its per-object settings, as stored by `write_3mf` (for tests and checks)."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read(CONFIG_ENTRY))
    out = {}
    for node in root.iter("object"):
        meta = {m.get("key"): m.get("value") for m in node.findall("metadata")}
        out[meta.pop("name")] = meta
    return out
