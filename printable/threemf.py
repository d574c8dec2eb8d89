"""3MF files that PrusaSlicer opens as projects: meshes, per-part settings and the print config.

The 3MF core (`3D/3dmodel.model`, the OPC `[Content_Types].xml` and `_rels/.rels`) is written here
directly from the mesh arrays (one formatting call per array, no XML tree), with two PrusaSlicer
project files beside it, as PrusaSlicer writes its own projects:

* `Metadata/Slic3r_PE.config`: the project's print, filament and printer settings, one
  `; key = value` line each (PrusaSlicer reads it back to front until a line that is not one), so a
  3MF sliced with nothing else (`prusa-slicer --export-gcode FILE.3mf`) has its bed, nozzle,
  filament and print settings;
* `Metadata/Slic3r_PE_model.config`: per object (`<object id>` = the model's object id) its own
  settings as `<metadata type="object" key value>`, and per volume (`<volume firstid lastid>`, a
  range of the object's triangles) its name, type and settings as `<metadata type="volume">`.

An object may hold several volumes (parts): a build plate is one object with one volume per copy of a
part, so PrusaSlicer's command line, which re-arranges the objects of a file it slices unless told
`--dont-arrange`, moves the plate as a whole and keeps its layout. The forks (SuperSlicer, Orca
Slicer, Bambu Studio) read the same files through their PrusaSlicer-3MF import; only PrusaSlicer's
reading is checked (by slicing, `tests/printable`).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

MODEL_ENTRY = "3D/3dmodel.model"
CONFIG_ENTRY = "Metadata/Slic3r_PE_model.config"
PROJECT_ENTRY = "Metadata/Slic3r_PE.config"
_CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">\n'
    ' <Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>\n'
    ' <Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>\n'
    "</Types>\n")
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">\n'
    ' <Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>\n'
    "</Relationships>\n")


@dataclasses.dataclass(frozen=True)
class Volume3MF:
    name: str
    vertices: np.ndarray  # (n, 3) mm, in the object's coordinates
    faces: np.ndarray  # (m, 3) vertex indices, counter-clockwise seen from outside
    settings: dict[str, str]  # PrusaSlicer option key -> value, this volume's own

    @classmethod
    def of(cls, name: str, mesh, settings: dict[str, str] | None = None, transform: np.ndarray | None = None):
        """From a trimesh mesh, optionally moved by a (4, 4) transform first."""
        v = np.asarray(mesh.vertices, dtype=np.float64)
        if transform is not None:
            v = v @ np.asarray(transform)[:3, :3].T + np.asarray(transform)[:3, 3]
        return cls(name, v, np.asarray(mesh.faces, dtype=np.int64), dict(settings or {}))


@dataclasses.dataclass(frozen=True)
class Object3MF:
    name: str
    volumes: tuple[Volume3MF, ...]
    settings: dict[str, str]  # per-object options
    transform: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))  # build item


def _attr(x: str) -> str:
    return quoteattr(str(x))


def _mesh_xml(volumes: tuple[Volume3MF, ...]) -> str:
    verts = np.concatenate([v.vertices for v in volumes])
    offsets = np.cumsum([0] + [len(v.vertices) for v in volumes[:-1]])
    tris = np.concatenate([v.faces + o for v, o in zip(volumes, offsets)])
    v = ('<vertex x="%.6f" y="%.6f" z="%.6f"/>\n' * len(verts)) % tuple(verts.ravel())
    t = ('<triangle v1="%d" v2="%d" v3="%d"/>\n' * len(tris)) % tuple(tris.ravel().tolist())
    return f"<mesh>\n<vertices>\n{v}</vertices>\n<triangles>\n{t}</triangles>\n</mesh>\n"


def _transform(t: np.ndarray) -> str:
    """3MF's 3 × 4 matrix (row vectors: p' = p · M) of a (4, 4) column-vector transform."""
    t = np.asarray(t, dtype=np.float64)
    return " ".join(f"{x:.9g}" for x in [*t[:3, :3].T.ravel(), *t[:3, 3]])


def _model_xml(objects: list[Object3MF]) -> str:
    body = [f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xml:lang="en-US" xmlns="{_CORE}">\n'
            '<metadata name="Application">Dogger co-design toolkit (printable.threemf)</metadata>\n<resources>\n']
    for i, obj in enumerate(objects, start=1):
        body.append(f'<object id="{i}" name={_attr(obj.name)} type="model">\n{_mesh_xml(obj.volumes)}</object>\n')
    body.append("</resources>\n<build>\n")
    body += [f'<item objectid="{i}" transform="{_transform(o.transform)}"/>\n' for i, o in enumerate(objects, 1)]
    body.append("</build>\n</model>\n")
    return "".join(body)


def _model_config_xml(objects: list[Object3MF]) -> str:
    out = ['<?xml version="1.0" encoding="UTF-8"?>\n<config>\n']
    for i, obj in enumerate(objects, start=1):
        out.append(f' <object id="{i}" instances_count="1">\n')
        for key, value in {"name": obj.name, **obj.settings}.items():
            out.append(f'  <metadata type="object" key={_attr(key)} value={_attr(value)}/>\n')
        first = 0
        for vol in obj.volumes:
            last = first + len(vol.faces) - 1
            out.append(f'  <volume firstid="{first}" lastid="{last}">\n')
            for key, value in {"name": vol.name, "volume_type": "ModelPart", **vol.settings}.items():
                out.append(f'   <metadata type="volume" key={_attr(key)} value={_attr(value)}/>\n')
            out.append("  </volume>\n")
            first = last + 1
        out.append(" </object>\n")
    out.append("</config>\n")
    return "".join(out)


def project_config_text(config: dict[str, str], header: str) -> str:
    """`Metadata/Slic3r_PE.config`: the header, then `; key = value` lines sorted by key (the form
    PrusaSlicer writes; it reads such lines from the end of the file up)."""
    for key, value in config.items():
        if "\n" in str(value) or len(key) < 3:
            raise ValueError(f"project config key {key!r}: PrusaSlicer cannot read this line back")
    return f"; {header}\n\n" + "".join(f"; {k} = {config[k]}\n" for k in sorted(config))


def write_3mf(path: Path, objects: list[Object3MF], project_config: str | None = None) -> None:
    """One 3MF: every object (its volumes as one mesh), placed by its build transform; the per-object
    and per-volume settings; the project config when given."""
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"3MF objects need distinct names: {names}")
    for obj in objects:
        if not obj.volumes or any(len(v.faces) == 0 for v in obj.volumes):
            raise ValueError(f"3MF object {obj.name!r}: every volume needs triangles")
    entries = {"[Content_Types].xml": _CONTENT_TYPES, "_rels/.rels": _RELS, MODEL_ENTRY: _model_xml(objects),
               CONFIG_ENTRY: _model_config_xml(objects)}
    if project_config is not None:
        entries[PROJECT_ENTRY] = project_config
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, data in entries.items():
            z.writestr(name, data)


# ----- reading back (tests and checks) --------------------------------------------------------


def read_settings(path: Path) -> dict[str, dict[str, str]]:
    """Object or volume name -> its own settings, as stored by `write_3mf` (volumes inherit nothing
    here: the object's settings are under the object's name)."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read(CONFIG_ENTRY))
    out = {}
    for node in root.iter("object"):
        meta = {m.get("key"): m.get("value") for m in node.findall("metadata")}
        out[meta.pop("name")] = meta
        for vol in node.findall("volume"):
            vmeta = {m.get("key"): m.get("value") for m in vol.findall("metadata")}
            out[vmeta.pop("name")] = vmeta
    return out


def read_project_config(path: Path) -> dict[str, str]:
    """The `; key = value` lines of a 3MF's `Metadata/Slic3r_PE.config`."""
    with zipfile.ZipFile(path) as z:
        text = z.read(PROJECT_ENTRY).decode()
    out = {}
    for line in text.splitlines():
        if line.startswith("; ") and " = " in line:
            key, value = line[2:].split(" = ", 1)
            out[key] = value
    return out


def read_volumes(path: Path) -> dict[str, np.ndarray]:
    """Volume name -> its triangles' vertices (k, 3, 3) in build (plate) coordinates."""
    with zipfile.ZipFile(path) as z:
        model = ET.fromstring(z.read(MODEL_ENTRY))
        config = ET.fromstring(z.read(CONFIG_ENTRY))
    ns = {"m": _CORE}
    meshes = {}
    for obj in model.iterfind("m:resources/m:object", ns):
        v = np.array([[float(e.get(a)) for a in "xyz"] for e in obj.iterfind("m:mesh/m:vertices/m:vertex", ns)])
        t = np.array([[int(e.get(a)) for a in ("v1", "v2", "v3")]
                      for e in obj.iterfind("m:mesh/m:triangles/m:triangle", ns)])
        meshes[obj.get("id")] = v[t]
    for item in model.iterfind("m:build/m:item", ns):
        m = np.array([float(x) for x in item.get("transform", "1 0 0 0 1 0 0 0 1 0 0 0").split()]).reshape(4, 3)
        tri = meshes[item.get("objectid")]
        meshes[item.get("objectid")] = tri @ m[:3] + m[3]
    out = {}
    for obj in config.iter("object"):
        tri = meshes[obj.get("id")]
        for vol in obj.findall("volume"):
            name = next(m.get("value") for m in vol.findall("metadata") if m.get("key") == "name")
            out[name] = tri[int(vol.get("firstid")): int(vol.get("lastid")) + 1]
    return out
